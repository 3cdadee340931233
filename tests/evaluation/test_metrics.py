"""The one metrics module (allocator/evaluation/metrics.py) and run record
(allocator/evaluation/run_record.py): E(t) of eq. (26) and its statistics on
hand-computed cases, slip, torque RMS, solve-time percentiles, fallback counts, the
``--json`` keys; a record without truth; the shared validation rules
(allocator/validation.py); the CLI's mode-list parser and table."""

import math

import numpy as np
import pytest

from allocator.cli.common import markdown_table, parse_modes
from allocator.errors import ConfigError, InputError, UnknownModeError
from allocator.evaluation import metrics
from allocator.evaluation.run_record import RunRecord, record_of_states
from allocator.wire.values import AllocatorState, PeriodTimings
from tests.helpers.records import slipping_record

JSON_KEYS = [
    "mean_error_m",
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "mean_abs_slip",
    "torque_rms_nm",
    "solve_us_p50",
    "solve_us_p99",
    "fallbacks",
    "wall_s",
    "mean_contact_slip_mps",
    "statuses",
    "wheels",  # the per-wheel entries, after the first schema's keys
    "slip_excited_fraction",
]
WHEEL_KEYS = [
    "mean_abs_slip_roll",
    "mean_abs_slip_steer",
    "max_abs_slip_roll",
    "max_abs_slip_steer",
    "left_out_roll",
    "left_out_steer",
    "torque_rms_nm_roll",
    "torque_rms_nm_steer",
    "mean_contact_slip_mps",
    "max_contact_slip_mps",
    "slipping_fraction",
]


def _record(actual=True) -> RunRecord:
    """Three periods with a 3-4-5 error, then 0, then 1 m."""
    desired = np.array([[3.0, 4.0, 0.1], [1.0, 1.0, 0.0], [0.0, -1.0, 2.0]])
    slip = np.zeros((3, 8))
    slip[:, 0] = [-0.3, 0.0, 0.6]
    torques = np.zeros((3, 8))
    torques[:, 7] = [3.0, 0.0, -3.0]  # RMS sqrt(6)
    return RunRecord(
        "qp",
        np.array([1e-3, 2e-3, 3e-3]),
        desired,
        np.zeros((3, 3)),
        slip,
        torques,
        np.array([1e-6, 2e-6, 3e-6]),
        np.ones((3, 8), bool),
        {"optimal": 1, "fallback_infeasible": 1, "fallback_overrun": 1},
        wall=0.5,
        actual=np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 3.0], [0.0, 0.0, 0.0]]) if actual else None,
        contact_slip=np.array([[0.1, 0, 0, 0], [0.2, 0, 0, 0], [0.3, 0, 0, 0]]) if actual else None,
    )


def test_tracking_error_is_the_planar_distance_of_eq_26():
    desired = np.array([[3.0, 4.0, 1.0], [-1.0, 2.0, 0.0]])
    actual = np.array([[0.0, 0.0, -2.0], [2.0, -2.0, 5.0]])  # psi plays no part
    np.testing.assert_array_equal(metrics.tracking_error(desired, actual), [5.0, 5.0])
    assert metrics.tracking_error(np.array([1.0, 1.0]), np.array([1.0, 2.0, 9.0])) == 1.0


def test_metrics_of_a_hand_computed_run():
    record = _record()
    np.testing.assert_array_equal(record.error, [5.0, 0.0, 1.0])
    m = record.metrics()
    assert list(m) == JSON_KEYS
    assert m["mean_error_m"] == 2.0 and m["max_error_m"] == 5.0 and m["final_error_m"] == 1.0
    assert m["rms_error_m"] == pytest.approx(math.sqrt(26 / 3), rel=1e-15)
    assert m["mean_abs_slip"][0] == pytest.approx(0.3) and m["mean_abs_slip"][1:] == [0.0] * 7
    assert m["torque_rms_nm"][7] == pytest.approx(math.sqrt(6)) and m["torque_rms_nm"][0] == 0.0
    assert m["solve_us_p50"] == pytest.approx(2.0) and m["solve_us_p99"] == pytest.approx(2.98)
    assert m["fallbacks"] == 2 and m["wall_s"] == 0.5
    assert m["mean_contact_slip_mps"][0] == pytest.approx(0.2)
    assert m["statuses"] == record.statuses


def test_a_record_without_truth_has_no_error_metrics():
    record = _record(actual=False)
    assert not record.has_truth and record.error is None
    m = record.metrics()
    assert list(m) == JSON_KEYS
    assert m["mean_error_m"] is None and m["mean_contact_slip_mps"] is None
    assert m["fallbacks"] == 2
    for wheel in m["wheels"].values():
        assert wheel["mean_contact_slip_mps"] is None and wheel["slipping_fraction"] is None
        assert wheel["max_contact_slip_mps"] is None and wheel["mean_abs_slip_roll"] is not None


@pytest.mark.parametrize("slipping", [1, 3])
def test_a_slip_on_one_wheel_shows_in_that_wheels_entry_only(slipping):
    """Regression (issue 13 item 8): only wheel 1 was reported, so a slip on wheel 3
    was invisible."""
    record = slipping_record(wheel=slipping)
    m = record.metrics()
    assert list(m["wheels"]) == ["1", "2", "3", "4"]
    for name, wheel in m["wheels"].items():
        assert list(wheel) == WHEEL_KEYS
        if int(name) == slipping:
            assert wheel["max_abs_slip_roll"] == 10.0 and wheel["max_abs_slip_steer"] == 0.5
            assert wheel["mean_contact_slip_mps"] > 0.03 and wheel["max_contact_slip_mps"] == 0.2
            assert 0.19 < wheel["slipping_fraction"] < 0.21
            assert 0.19 < wheel["left_out_roll"] == wheel["left_out_steer"] < 0.21
        else:
            assert wheel["max_abs_slip_roll"] == wheel["max_abs_slip_steer"] == 1e-3
            assert wheel["slipping_fraction"] == 0.0 and wheel["left_out_roll"] == 0.0


def test_the_wheel_entries_are_the_per_joint_keys_to_the_bit():
    """The per-wheel keys repeat the first schema's per-joint and per-wheel values
    (roll_i at joint 2i - 2, steer_i at 2i - 1), not a second computation of them."""
    m = slipping_record(wheel=2).metrics()
    for i, wheel in enumerate(m["wheels"].values()):
        assert wheel["mean_abs_slip_roll"] == m["mean_abs_slip"][2 * i]
        assert wheel["mean_abs_slip_steer"] == m["mean_abs_slip"][2 * i + 1]
        assert wheel["torque_rms_nm_roll"] == m["torque_rms_nm"][2 * i]
        assert wheel["torque_rms_nm_steer"] == m["torque_rms_nm"][2 * i + 1]
        assert wheel["mean_contact_slip_mps"] == m["mean_contact_slip_mps"][i]


def test_slipping_fraction_counts_periods_above_the_threshold():
    contact = np.array([[0.0, 0.02, 0.0, 0.0], [0.011, 0.02, 0.0, 0.0], [0.01, 0.0, 0.0, 0.0]])
    wheels = metrics.wheel_metrics(
        np.zeros((3, 8)), np.zeros((3, 8)), np.ones((3, 8), bool), contact
    )
    assert metrics.SLIPPING_CONTACT_SPEED == 0.01  # strictly above it slips
    assert [w["slipping_fraction"] for w in wheels.values()] == [1 / 3, 2 / 3, 0.0, 0.0]


def test_contact_slip_speed_per_wheel():
    slip = np.array([[[3.0, 4.0], [0.0, 1.0], [0.0, 0.0], [-6.0, 8.0]]])  # (1, 4, 2)
    np.testing.assert_array_equal(metrics.contact_slip_speed(slip), [[5.0, 1.0, 0.0, 10.0]])


def _state(seq: int, pose, pose_error, status="optimal"):
    return AllocatorState(
        "pcv-1",
        seq,
        seq * 1e-3,
        "qp",
        "daqp",
        np.asarray(pose, float),
        np.zeros(3),
        np.full(8, 0.1 * seq),
        np.ones(8, bool),
        True,
        np.asarray(pose_error, float),
        None,
        status,
        "",
        3,
        1e-5 * seq,
        0.0,
        PeriodTimings(),
    )


def test_record_of_states_takes_desired_as_estimated_plus_pose_error():
    states = [
        _state(0, [1.0, 2.0, 0.0], [0.5, -0.5, 0.1]),
        None,
        _state(2, [0.0, 0.0, 1.0], [3.0, 4.0, 0.0], "fallback_overrun"),
    ]
    record = record_of_states(
        "qp", np.array([0.0, 1e-3, 2e-3]), states, np.zeros((3, 8)), actual=np.zeros((3, 3))
    )
    np.testing.assert_array_equal(record.desired[0], [1.5, 1.5, 0.1])
    assert np.isnan(record.desired[1]).all() and np.isnan(record.slip[1]).all()
    assert np.isnan(record.solve_time[1]) and not record.subset[1].any()
    assert record.error[2] == 5.0
    assert record.statuses == {"optimal": 1, "fallback_overrun": 1}


def test_one_mode_list_parser():
    assert parse_modes(" pinv, qp ,", "--modes") == ["pinv", "qp"]
    for bad in ("pinv,lqr", " , "):
        with pytest.raises(UnknownModeError, match="--compare: unknown mode"):
            parse_modes(bad, "--compare")


def test_markdown_table_pads_short_rows():
    table = markdown_table([("a", "l"), ("b", "r"), ("c", "r")], [["1", "2", "3"], ["x"]])
    assert table.splitlines() == ["| a | b | c |", "|---|---:|---:|", "| 1 | 2 | 3 |", "| x | | |"]


@pytest.mark.parametrize(
    "value, rules, reason",
    [
        (True, {}, "a number"),
        ("1.0", {}, "a number"),
        ([1.0], {}, "a number"),
        (math.nan, {}, "finite"),
        (math.inf, {}, "finite"),
        (math.nan, {"allow_inf": True}, "a number"),
        (math.inf, {"allow_inf": True}, None),
        (np.float32(2.0), {}, None),
        (np.int64(3), {}, None),
        (0.0, {"low": 0.0, "strict_low": True}, "> 0.0"),
        (-1, {"low": 0.0}, ">= 0.0"),
        (3.0, {"high": 2.0}, "<= 2.0"),
        (2.0, {"low": 0.0, "high": 2.0}, None),
    ],
)
def test_one_number_rule(value, rules, reason):
    from allocator.validation import number_problem

    assert number_problem(value, **rules) == reason


def test_the_api_config_and_codec_word_a_bad_number_alike():
    from allocator.config import Table
    from allocator.validation import as_number

    with pytest.raises(InputError, match=r"^speed: must be <= 2.0. Got: 3.0$"):
        as_number("speed", 3.0, high=2.0)
    with pytest.raises(ConfigError, match=r"^f.toml: t.speed: must be <= 2.0 \(got 3.0\)$"):
        Table({"speed": 3.0}, "f.toml", "t.").number("speed", high=2.0)
    with pytest.raises(ConfigError, match="must be finite"):
        Table({"speed": math.inf}, "f.toml", "t.").number("speed")
    with pytest.raises(ConfigError, match="must be an integer"):
        Table({"seed": 1.5}, "f.toml", "").integer("seed")


def test_the_slip_excited_fraction_counts_periods_with_any_wheel_slipping():
    """Issue 13 item 6: a period counts once however many wheels slip in it, and only
    above 1 cm/s of true contact slip."""
    from allocator.evaluation.metrics import slip_excited_fraction

    contact = np.zeros((10, 4))
    contact[0, 0] = contact[0, 3] = 0.02  # two wheels, one period
    contact[1, 2] = 0.011
    contact[2, 1] = 0.01  # not above the threshold
    assert slip_excited_fraction(contact) == pytest.approx(0.2)
    record = slipping_record(wheel=3)
    m = record.metrics()
    assert m["slip_excited_fraction"] == pytest.approx(m["wheels"]["3"]["slipping_fraction"])
    assert _record(actual=False).metrics()["slip_excited_fraction"] is None
