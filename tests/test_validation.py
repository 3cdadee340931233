"""Input validation at the library API, the config files and the trajectories:
every case of tests/helpers/bad_inputs.py (wrong sizes, NaN/inf, out-of-range values,
wrong types, unknown modes and backends, trajectories beyond the vehicle's limits,
bad config files) is rejected with its typed error naming the argument or key."""

import math

import numpy as np
import pytest

from allocator.control.trajectory import (
    MAX_ACCELERATION,
    MAX_SPEED,
    Circle,
    Hold,
    Line,
    Sine,
    Trajectory,
    Waypoints,
)
from allocator.errors import PcvError
from tests.helpers import bad_inputs
from tests.helpers.bad_inputs import CASES


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("case", CASES, ids=[f"{c.klass}: {c.label}" for c in CASES])
def test_bad_input_is_rejected_with_a_typed_error_naming_it(case):
    with pytest.raises(case.error) as caught:
        case.call()
    assert isinstance(caught.value, PcvError)
    assert case.names in str(caught.value), str(caught.value)


def test_every_class_has_cases():
    counts = {klass: sum(c.klass == klass for c in CASES) for klass in bad_inputs.CLASSES}
    assert {c.klass for c in CASES} == set(bad_inputs.CLASSES)
    assert min(counts.values()) >= 8, counts


@pytest.mark.parametrize(
    "segment",
    [
        Line(10.0, MAX_SPEED, 0.3, 1.5 * MAX_SPEED / MAX_ACCELERATION),  # both limits exactly
        Circle(10.0, 1.0, 1.0 / MAX_ACCELERATION),  # centripetal at the limit
        Sine(10.0, 0.2, 0.5, 5.0, 0.0, 2.0),  # the paper's
        Waypoints((0.0, 1.0, 2.0), ((0.0, 0.0), (0.5, 0.2), (1.0, 0.0))),
        Hold(1.0),
    ],
    ids=lambda s: type(s).__name__,
)
def test_segments_at_or_within_the_limits_are_accepted_and_stay_within_them(segment):
    speed, acceleration = segment.peaks()
    assert speed <= MAX_SPEED * (1 + 1e-9) and acceleration <= MAX_ACCELERATION * (1 + 1e-9)
    trajectory = Trajectory([segment])
    for t in np.linspace(0.0, trajectory.duration, 401):
        reference = trajectory.reference(float(t))
        assert np.linalg.norm(reference.velocity[:2]) <= speed * (1 + 1e-9) + 1e-12
        assert np.linalg.norm(reference.acceleration[:2]) <= acceleration * (1 + 1e-9) + 1e-12
        assert reference.velocity[2] == reference.acceleration[2] == 0.0  # heading held


def test_sine_peaks_are_the_sampled_maxima():
    """The analytic peak speed is attained; the acceleration bound is exact after the
    ramp and within 1 % of the sampled maximum on the paper's sine."""
    sine = Sine(50.0, 0.2, 0.5, 5.0, 0.0, 0.0)
    samples = np.array([sine.evaluate(t) for t in np.linspace(0, 50, 20001)])
    speed, acceleration = sine.peaks()
    assert np.hypot(samples[:, 2], samples[:, 3]).max() == pytest.approx(speed, rel=1e-6)
    assert np.hypot(samples[:, 4], samples[:, 5]).max() == pytest.approx(acceleration, rel=1e-3)


def test_waypoint_peaks_bound_the_curve():
    points = Waypoints((0.0, 1.0, 2.5, 4.0), ((0.0, 0.0), (0.5, 0.1), (0.9, 0.6), (1.0, 1.2)))
    samples = np.array([points.evaluate(t) for t in np.linspace(0, 4, 8001)])
    speed, acceleration = points.peaks()
    assert np.hypot(samples[:, 2], samples[:, 3]).max() == pytest.approx(speed, rel=1e-6)
    assert np.hypot(samples[:, 4], samples[:, 5]).max() == pytest.approx(acceleration, rel=1e-6)


def test_the_paper_configs_are_within_the_limits():
    from pcv_sim.experiment import load_experiment

    for name in ("paper", "paper-per-frame"):
        experiment = load_experiment(bad_inputs.ROOT / "configs" / f"{name}.toml")
        for segment in experiment.trajectory.segments:
            speed, acceleration = segment.peaks()
            assert speed < MAX_SPEED / 5 and acceleration < MAX_ACCELERATION / 10


def test_a_rejected_frame_leaves_the_controller_as_it_was():
    from allocator import Controller
    from allocator.errors import InputError

    controller = Controller(bad_inputs.VEHICLE, "qp")
    good = (np.zeros(8), np.full(8, 0.1), 1e-3, bad_inputs.REST)
    twin = Controller(bad_inputs.VEHICLE, "qp")
    for bad in (
        (np.zeros(8), np.full(8, math.nan), 1e-3, bad_inputs.REST),
        (np.zeros(8), np.full(8, 0.1), -1.0, bad_inputs.REST),
        (np.zeros(8), np.full(8, 0.1), 1e-3, (np.zeros(3), np.full(3, math.inf), np.zeros(3))),
    ):
        with pytest.raises(InputError):
            controller.step(*bad)
    np.testing.assert_array_equal(controller.step(*good).torques, twin.step(*good).torques)
