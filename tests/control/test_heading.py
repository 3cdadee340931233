"""Heading profiles of trajectory segments (issue 13 item 4): the desired pose, twist and
acceleration agree (the yaw rate is the derivative of the heading, numerically), the
limits hold with one-line errors naming the field, the heading chains continuously."""

import math

import numpy as np
import pytest

from allocator import ConfigError
from allocator.config import Table
from allocator.control.heading import (
    MAX_YAW_ACCELERATION,
    MAX_YAW_RATE,
    HeadingWaypoints,
    Tangent,
    YawRate,
)
from allocator.control.trajectory import (
    Circle,
    Hold,
    Line,
    Sine,
    Trajectory,
    Waypoints,
    trajectory_from_table,
)
from allocator.errors import InputError

WAYPOINTS = Waypoints((0.0, 1.0, 3.0), ((0.0, 0.0), (0.2, 0.1), (0.5, 0.6)))
HEADINGS = HeadingWaypoints((0.0, 1.0, 2.5), (0.0, 0.4, -0.3))
#: (name, segment, start heading): every kind of heading on the segments it fits
HEADED = [
    ("rate-line", Line(5.0, 0.4, 0.3, 1.0, YawRate(0.7, 1.5)), 0.2),
    ("rate-hold", Hold(4.0, YawRate(-0.6, 2.0)), 0.0),
    ("rate-sine", Sine(6.0, 0.3, 0.2, 2.0, 0.0, 1.0, YawRate(0.5)), 0.0),
    ("waypoints-waypoints", Waypoints(WAYPOINTS.times, WAYPOINTS.points, HEADINGS), 0.0),
    ("waypoints-circle", Circle(4.0, 0.3, 1.0, 0.0, False, 1.0, HEADINGS), 1.0),
    ("tangent-line", Line(3.0, 0.4, 0.8, 1.0, Tangent(0.1)), 0.9),
    ("tangent-circle", Circle(6.0, 0.5, 1.2, 0.4, True, 1.5, Tangent()), 0.4),
    ("tangent-circle-right", Circle(6.0, 0.5, 1.2, 0.4, False, 0.0, Tangent(-0.5)), -0.1),
    ("tangent-sine", Sine(8.0, 0.3, 0.3, 2.5, 0.2, 1.0, Tangent()), 0.2 + math.atan(0.3 * 2.5133)),
]


def _derivative(f, t: float, eps: float = 1e-6) -> np.ndarray:
    return (np.asarray(f(t + eps)) - np.asarray(f(t - eps))) / (2 * eps)


@pytest.mark.parametrize(("name", "segment", "psi"), HEADED, ids=[h[0] for h in HEADED])
def test_yaw_rate_and_acceleration_are_the_derivatives_of_the_heading(name, segment, psi):
    trajectory = Trajectory([segment], (0.3, -0.2, psi))
    for t in np.linspace(0.013, segment.duration - 0.013, 37):
        now = trajectory.reference(float(t))
        rate = _derivative(lambda s: trajectory.reference(s).pose, float(t))
        acceleration = _derivative(lambda s: trajectory.reference(s).velocity, float(t))
        np.testing.assert_allclose(rate, now.velocity, atol=2e-6)
        np.testing.assert_allclose(acceleration, now.acceleration, atol=2e-5)
    assert trajectory.reference(0.0).pose[2] == pytest.approx(psi, abs=1e-12)


@pytest.mark.parametrize(("name", "segment", "psi"), HEADED, ids=[h[0] for h in HEADED])
def test_the_peaks_bound_the_sampled_yaw_rate_and_acceleration(name, segment, psi):
    rate, acceleration = segment.heading.peaks(segment)
    samples = np.array(
        [
            segment.heading.evaluate(float(t), segment)
            for t in np.linspace(0, segment.duration, 4001)
        ]
    )
    assert np.abs(samples[:, 1]).max() <= rate * (1 + 1e-9)
    assert np.abs(samples[:, 2]).max() <= acceleration * (1 + 1e-9)
    assert np.abs(samples[:, 1]).max() >= 0.95 * rate  # tight: each peak is reached
    if not isinstance(segment.heading, Tangent) or segment.ramp == 0.0:
        assert np.abs(samples[:, 2]).max() >= 0.95 * acceleration


@pytest.mark.parametrize(
    "segment",
    [s for _, s, _ in HEADED if isinstance(s.heading, Tangent)],
    ids=lambda s: type(s).__name__,
)
def test_a_tangent_heading_points_along_the_velocity(segment):
    offset = segment.heading.offset
    trajectory = Trajectory([segment], (0.0, 0.0, segment.heading.start_heading(segment)))
    for t in np.linspace(0.5, segment.duration - 1e-6, 17):
        reference = trajectory.reference(float(t))
        vx, vy = reference.velocity[:2]
        along = math.remainder(reference.pose[2] - offset - math.atan2(vy, vx), 2 * math.pi)
        assert along == pytest.approx(0.0, abs=1e-9)


def test_a_heading_chains_continuously_and_holds_at_the_end():
    trajectory = Trajectory(
        [
            Line(4.0, 0.3, 0.0, 1.0, YawRate(0.5, 1.0)),
            Hold(2.0),
            Hold(3.0, HeadingWaypoints((0.0, 3.0), (0.0, -1.0))),
        ],
        (0.0, 0.0, 0.25),
    )
    for boundary in trajectory.starts[1:-1]:
        before, after = (trajectory.reference(boundary + d) for d in (-1e-9, 1e-9))
        assert after.pose[2] == pytest.approx(before.pose[2], abs=1e-8)
    first_turn = 0.5 * (4.0 - 0.5)  # rate (duration - ramp / 2)
    assert trajectory.headings == pytest.approx(
        [0.25, 0.25 + first_turn] * 1 + [0.25 + first_turn, 0.25 + first_turn - 1.0]
    )
    assert trajectory.yaw_rate_steps() == [-0.5, 0.0]
    end = trajectory.reference(100.0)
    assert end.pose[2] == pytest.approx(0.25 + first_turn - 1.0) and not end.velocity.any()


def test_blend_removes_a_yaw_rate_step_and_stop_ramp_stops_the_turn():
    segments = [
        Line(4.0, 0.3, 0.0, 1.0, YawRate(0.5, 1.0)),
        Line(4.0, 0.3, 0.0, 0.0, YawRate(-0.5)),
    ]
    stepped, smooth = Trajectory(segments), Trajectory(segments, blend=1.0, stop_ramp=2.0)
    assert stepped.yaw_rate_steps() == [-1.0]
    jump = stepped.reference(4.0).velocity[2] - stepped.reference(4.0 - 1e-9).velocity[2]
    assert jump == pytest.approx(-1.0)
    before, after = smooth.reference(4.0 - 1e-9), smooth.reference(4.0)
    assert after.velocity[2] == pytest.approx(before.velocity[2], abs=1e-6)
    assert smooth.reference(6.0).velocity[2] == pytest.approx(-0.5)
    # the blend's heading offset -dw T / 2 carries on, as the velocity's does
    late = smooth.reference(7.0).pose[2] - stepped.reference(7.0).pose[2]
    assert late == pytest.approx(1.0 * 1.0 / 2)
    ts = np.linspace(3.5, 10.5, 7001)
    refs = [smooth.reference(float(t)) for t in ts]
    psi, w, alpha = (
        np.array([getattr(r, f)[2] for r in refs]) for f in ("pose", "velocity", "acceleration")
    )
    dt = ts[1] - ts[0]
    np.testing.assert_allclose(np.diff(psi) / dt, (w[1:] + w[:-1]) / 2, atol=1e-5)
    np.testing.assert_allclose(np.diff(w) / dt, (alpha[1:] + alpha[:-1]) / 2, atol=1e-4)
    rest = smooth.reference(10.0)
    assert not rest.velocity.any() and not rest.acceleration.any()


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: YawRate(3.5), "heading.rate: implies a peak yaw rate of 3.5 rad/s"),
        (lambda: YawRate(math.nan), "heading.rate: must be finite"),
        (
            lambda: Line(3.0, 0.2, 0.0, 0.0, YawRate(2.0, 0.2)),
            r"heading: implies a peak yaw acceleration of 15 rad/s\^2 = 859 deg/s\^2 "
            r"\(the rate heading\), above the limit 8.0 rad/s\^2",
        ),
        (
            lambda: Line(3.0, 0.2, 0.0, 0.0, YawRate(1.0, 4.0)),
            "heading.ramp: must be at most the segment's duration",
        ),
        (
            lambda: Hold(3.0, Tangent()),
            "heading: a tangent heading needs a line, sine or circle segment",
        ),
        (
            lambda: Circle(3.0, 0.5, 0.15, heading=Tangent()),
            "heading: implies a peak yaw rate of 3.33 rad/s",
        ),
        (lambda: Sine(3.0, 0.5, 0.1, 0.5, heading=Tangent()), "heading: implies a peak yaw rate"),
        (
            lambda: Hold(2.0, HeadingWaypoints((0.0, 3.0), (0.0, 1.0))),
            r"heading.points: the last time \(3 s\) must be at most the segment's duration \(2 s\)",
        ),
        (
            lambda: Hold(2.0, HeadingWaypoints((0.0, 0.5), (0.0, 2.0))),
            "heading: implies a peak yaw rate of 6",
        ),
        (lambda: HeadingWaypoints((0.0,), (0.0,)), "heading.points: must be 2 to"),
        (
            lambda: HeadingWaypoints((0.0, 1.0, 0.5), (0.0, 1.0, 2.0)),
            "heading.points: times must start at 0 and increase",
        ),
        (lambda: Line(3.0, 0.2, heading="rate"), "heading: must be None, a YawRate"),
        (
            lambda: Trajectory([Line(3.0, 0.2, 1.0, heading=Tangent())]),
            r"segments\[0\].heading: a tangent heading starts at 57.2958 deg, but the heading "
            r"there \(the start pose's psi\) is 0 deg",
        ),
        (
            lambda: Trajectory([Hold(2.0, YawRate(2.9)), Hold(2.0, YawRate(-2.9))], blend=1.0),
            "blend: implies a peak yaw rate of 8.7 rad/s",
        ),
        (
            lambda: Trajectory([Hold(2.0, YawRate(2.9))], stop_ramp=0.1),
            r"stop_ramp: implies a peak yaw acceleration of 43.5 rad/s\^2",
        ),
    ],
)
def test_headings_beyond_the_limits_are_refused_naming_the_field(build, message):
    with pytest.raises(InputError, match=message) as info:
        build()
    assert "\n" not in str(info.value)


def test_the_limits_are_those_documented():
    assert (MAX_YAW_RATE, MAX_YAW_ACCELERATION) == (3.0, 8.0)


def test_a_tangent_chain_checks_its_joins():
    circle = Circle(math.pi, 0.5, 0.5, 0.0, True, 0.0, Tangent())  # turns by pi
    Trajectory([circle, Circle(2.0, 0.5, 0.5, math.pi, False, 0.0, Tangent())])
    with pytest.raises(
        InputError, match=r"segments\[1\].heading: .*segments\[0\]'s end\) is 180 deg"
    ):
        Trajectory([circle, Circle(2.0, 0.5, 0.5, 0.0, False, 0.0, Tangent())])
    # a whole turn later the tangent agrees again (headings compared modulo 2 pi)
    full = Circle(2 * math.pi, 0.5, 0.5, 0.0, True, 0.0, Tangent())
    chained = Trajectory([full, Line(1.0, 0.3, 0.0, 0.0, Tangent())])
    assert chained.reference(7.0).pose[2] == pytest.approx(2 * math.pi)


def table(segments, start=None, **options):
    data = {"segments": segments, **options}
    if start is not None:
        data["start_pose"] = start
    return Table(data, "exp.toml", "trajectory.")


def test_config_builds_each_heading_kind():
    built = trajectory_from_table(
        table(
            [
                {
                    "kind": "line",
                    "duration": 4.0,
                    "speed": 0.3,
                    "heading": {"kind": "rate", "rate_deg": 30.0, "ramp": 1.0},
                },
                {
                    "kind": "hold",
                    "duration": 2.0,
                    "heading": {"kind": "waypoints", "points": [[0, 90], [2.0, 0.0]]},
                },
                {
                    "kind": "circle",
                    "duration": 3.0,
                    "speed": 0.3,
                    "radius": 1.0,
                    "direction_deg": 175.0,
                    "heading": {"kind": "tangent", "offset_deg": -90.0},
                },
            ],
            [0.0, 0.0, 70.0],
        )
    )
    line, hold, circle = built.segments
    assert line.heading == YawRate(math.radians(30.0), 1.0)
    assert hold.heading.times == (0.0, 2.0) and hold.heading.headings == pytest.approx(
        (math.pi / 2, 0.0)
    )
    assert circle.heading == Tangent(math.radians(-90.0))
    assert built.reference(4.0).pose[2] == pytest.approx(math.radians(70.0 + 30.0 * 3.5))
    assert built.reference(6.0).pose[2] == pytest.approx(math.radians(70.0 + 30.0 * 3.5 - 90.0))


@pytest.mark.parametrize(
    ("heading", "key", "text"),
    [
        ({"kind": "spin"}, "heading.kind", "must be one of rate, waypoints, tangent"),
        ({"kind": "rate"}, "heading.rate_deg", "missing key"),
        (
            {"kind": "rate", "rate_deg": 200.0},
            "heading.rate_deg",
            "implies a peak yaw rate of 3.49 rad/s = 200 deg/s",
        ),
        (
            {"kind": "rate", "rate_deg": 30.0, "ramp": 9.0},
            "heading.ramp",
            "must be at most the segment's duration (4 s)",
        ),
        ({"kind": "rate", "rate_deg": 30.0, "rampe": 1.0}, "heading.rampe", "unknown key"),
        ({"kind": "waypoints", "points": [[0, 0]]}, "heading.points", "must be a list of 2 to"),
        (
            {"kind": "waypoints", "points": [[0, 0], ["a", 1]]},
            "heading.points",
            "must be a list of [t, heading_deg] numbers",
        ),
        (
            {"kind": "waypoints", "points": [[0, 0], [0.5, 180]]},
            "heading",
            "implies a peak yaw rate",
        ),
        ({"kind": "tangent", "offset_deg": "ahead"}, "heading.offset_deg", "must be a number"),
        ({"kind": "tangent"}, "heading", "a tangent heading starts at 10 deg"),
        ("rate", "heading", "must be a table"),
    ],
)
def test_bad_headings_in_a_file_name_the_key(heading, key, text):
    segment = {
        "kind": "line",
        "duration": 4.0,
        "speed": 0.3,
        "direction_deg": 10.0,
        "heading": heading,
    }
    with pytest.raises(ConfigError) as info:
        trajectory_from_table(table([segment]))
    assert info.value.key == f"trajectory.segments[0].{key}"
    assert text in str(info.value) and "\n" not in str(info.value)
