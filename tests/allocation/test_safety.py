"""Safe torques, always: whatever wrench, steering angles, slip ratios, motor limits,
friction and normal loads arrive, every allocation mode returns finite torques within
the motor limits, and a QP that is infeasible, fails or overruns its time budget is
replaced by the saturated pseudo-inverse with the reason in the status.

Property tests (hypothesis, derandomized with a fixed number of examples so CI runs
the same inputs every time); the solvers are the real daqp and osqp.
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from allocator import Allocator, AllocatorConfig, Controller, QpWeights, load_vehicle
from allocator.allocation import STATUSES
from allocator.allocation.allocator import SLIP_CAP, WRENCH_CAP
from allocator.control.controller import MAX_JOINT_RATE
from allocator.control.modes import CONTROLLER_MODES
from allocator.control.reference import Reference
from allocator.validation import MAX_PERIOD, MIN_PERIOD
from tests.helpers import VEHICLE_PATH

VEHICLE = load_vehicle(VEHICLE_PATH)
PROFILE = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)

# numbers from the ordinary range, huge (up to the largest float), tiny (subnormal) and 0
ordinary = st.floats(-1e3, 1e3)
huge = st.floats(-1.7976931348623157e308, 1.7976931348623157e308)
tiny = st.floats(-1e-300, 1e-300)
special = st.sampled_from(
    [0.0, -0.0, 5e-324, -5e-324, 1.7976931348623157e308, -1.7976931348623157e308, 1e154, -1e154]
)
number = st.one_of(ordinary, huge, tiny, special)


def vectors(size, elements=number):
    return st.lists(elements, min_size=size, max_size=size).map(np.array)


angles = st.one_of(
    st.floats(-math.pi, math.pi),
    st.floats(-1e6, 1e6),
    st.sampled_from([0.0, math.pi / 2, -math.pi / 2, math.pi, 1e300]),
)
limits = st.one_of(st.floats(1e-3, 1e4), st.sampled_from([1e-3, 20.0, 1e4]))
loads = vectors(4, st.one_of(st.floats(0.0, 1e7), st.sampled_from([0.0, 5e-324, 1e300])))

# (mode, solver, config): every allocation mode and the paths to each fallback
VARIANTS = {
    "pinv": ("pinv", "daqp", AllocatorConfig()),
    "pinv_plain": ("pinv", "daqp", AllocatorConfig(null_space_gain=(0.0, 0.0))),
    "qp_daqp": ("qp", "daqp", AllocatorConfig()),
    "qp_osqp": ("qp", "osqp", AllocatorConfig()),
    "qp_hard_equality": ("qp", "daqp", AllocatorConfig(weights=QpWeights(tracking=None))),
    "qp_overrun": ("qp", "daqp", AllocatorConfig(time_budget=0.0)),
    "qp_solver_error": ("qp", "daqp", AllocatorConfig(solver_settings={"iter_limit": 1})),
    "qp_osqp_solver_error": ("qp", "osqp", AllocatorConfig(solver_settings={"max_iter": 1})),
}


def limited_vehicle(roll_limit, steer_limit):
    return dataclasses.replace(VEHICLE, roll_torque_max=roll_limit, steer_torque_max=steer_limit)


def plain_pinv(vehicle, wrench, steer, feedforward):
    """The saturated pseudo-inverse every fallback must return."""
    return (
        Allocator(vehicle, "pinv", config=AllocatorConfig(null_space_gain=(0.0, 0.0)))
        .allocate(wrench, steer, feedforward=feedforward)
        .torques
    )


def assert_safe(result, vehicle):
    torques = result.torques
    assert torques.shape == (8,) and np.isfinite(torques).all(), torques
    assert np.all(np.abs(torques) <= vehicle.torque_max), (torques, vehicle.torque_max)
    assert result.status in STATUSES
    # telemetry goes on the wire (messages require finite, >= 0)
    for value in (result.residual, result.violation, result.solve_time):
        assert math.isfinite(value) and value >= 0.0, result
    if result.fallback:
        assert result.detail


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("variant", VARIANTS)
@PROFILE
@given(
    wrench=vectors(3),
    steer=vectors(4, angles),
    slip=vectors(8),
    roll_limit=limits,
    steer_limit=limits,
    mu=st.floats(1e-3, 10.0),
    normal_load=st.none() | loads,
    feedforward=st.none() | vectors(8),
)
@example(
    wrench=np.array([1.7976931348623157e308] * 3),
    steer=np.zeros(4),
    slip=np.full(8, -1.7976931348623157e308),
    roll_limit=20.0,
    steer_limit=20.0,
    mu=0.8,
    normal_load=None,
    feedforward=None,
)  # the regressions: NaN torques in pinv
@example(
    wrench=np.array([5e-324, 0.0, -5e-324]),
    steer=np.zeros(4),
    slip=np.zeros(8),
    roll_limit=1e-3,
    steer_limit=1e-3,
    mu=1e-3,
    normal_load=np.zeros(4),
    feedforward=np.full(8, 1e300),
)
def test_every_allocation_is_finite_and_within_the_motor_limits(
    variant, wrench, steer, slip, roll_limit, steer_limit, mu, normal_load, feedforward
):
    mode, solver, config = VARIANTS[variant]
    vehicle = limited_vehicle(roll_limit, steer_limit)
    allocator = Allocator(vehicle, mode, solver, dataclasses.replace(config, mu=mu))
    for _ in range(2):  # the second call has a previous torque and remembered slip
        result = allocator.allocate(wrench, steer, slip, normal_load, feedforward)
        assert_safe(result, vehicle)
    if variant in ("qp_daqp", "qp_osqp"):  # absurd inputs do not spoil the solver for later
        allocator.reset()  # forget the slip memory and smoothing, not the solver workspace
        after = allocator.allocate([30.0, -10.0, 2.0], [0.1, 0.2, -0.3, 0.0])
        assert after.status == "optimal", after
    if variant == "qp_overrun":  # a zero budget: always a fallback, overrun unless it failed first
        assert result.status in ("fallback_overrun", "fallback_infeasible", "fallback_solver_error")
    if result.fallback:
        np.testing.assert_array_equal(
            result.torques, plain_pinv(vehicle, wrench, steer, feedforward)
        )


@pytest.mark.parametrize(
    "variant, status",
    [
        ("qp_overrun", "fallback_overrun"),
        ("qp_solver_error", "fallback_solver_error"),
        ("qp_osqp_solver_error", "fallback_solver_error"),
    ],
)
def test_each_fallback_is_reported_with_its_reason(variant, status):
    mode, solver, config = VARIANTS[variant]
    result = Allocator(VEHICLE, mode, solver, config).allocate(
        [3000.0, 0.0, 0.0], [0.3, 0, -0.2, 1]
    )
    assert (result.status, result.fallback) == (status, True)
    assert result.detail  # e.g. "solve exceeded 0 us", "daqp exitflag -4", "osqp: ..."
    assert np.all(np.abs(result.torques) <= VEHICLE.torque_max)


def test_an_infeasible_hard_equality_falls_back_to_the_saturated_pseudo_inverse():
    mode, solver, config = VARIANTS["qp_hard_equality"]
    wrench, steer = np.array([30000.0, 0.0, 0.0]), np.zeros(4)
    result = Allocator(VEHICLE, mode, solver, config).allocate(wrench, steer)
    assert result.status == "fallback_infeasible"
    np.testing.assert_array_equal(result.torques, plain_pinv(VEHICLE, wrench, steer, None))
    assert np.max(np.abs(result.torques) / VEHICLE.torque_max) == pytest.approx(1.0)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
@pytest.mark.parametrize("mode", ["pinv", "qp"])
def test_regression_huge_wrench_and_slip_gave_nan_torques(mode):
    """Before the fix: a wrench near the largest float overflowed (C^T)^+ F to inf and
    saturate() turned inf * 0 into NaN; a slip of 1e308 did the same in N K_1 S."""
    big = 1.7976931348623157e308
    allocator = Allocator(VEHICLE, mode)
    for wrench, slip in (
        ([big, big, big], np.zeros(8)),
        ([10.0, 0, 0], np.full(8, big)),
        ([10.0, 0, 0], np.full(8, -big)),
    ):
        result = allocator.allocate(wrench, np.zeros(4), slip)
        assert_safe(result, VEHICLE)
    # a huge wrench is scaled, not dropped: the vehicle still pushes that way, at the limit
    result = Allocator(VEHICLE, "pinv").allocate([big, 0.0, 0.0], np.zeros(4))
    assert (VEHICLE.jacobian(np.zeros(4)).T @ result.torques)[0] > 0
    assert np.max(np.abs(result.torques) / VEHICLE.torque_max) == pytest.approx(1.0)
    assert WRENCH_CAP > 1e6 and SLIP_CAP > 10  # far above any in-range input


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_regression_an_absurd_request_spoiled_the_following_periods(solver):
    """Before the fix: after one request with a feedforward near the largest float (or
    loads of 1e300 N) the osqp workspace and the smoothing term kept every later,
    ordinary request failing (fallback forever)."""
    allocator, fresh = Allocator(VEHICLE, "qp", solver), Allocator(VEHICLE, "qp", solver)
    wrench, steer = np.array([30.0, 0.0, 1.0]), np.zeros(4)
    for absurd in (
        dict(feedforward=np.full(8, 1.7e308)),
        dict(normal_load=np.full(4, 1e300)),
        dict(slip=np.full(8, 1e308)),
        dict(wrench=[1e308, 0.0, 0.0]),
        dict(feedforward=np.full(8, -1e300)),
    ):
        assert_safe(allocator.allocate(**{"wrench": wrench, "steer": steer, **absurd}), VEHICLE)
        after = allocator.allocate(wrench, steer)
        assert after.status == "optimal", (absurd, after)
        fresh.torque_prev = allocator.torque_prev.copy()
    np.testing.assert_allclose(
        after.torques, Allocator(VEHICLE, "qp", solver).allocate(wrench, steer).torques, atol=0.5
    )  # the same request, up to the smoothing memory


def test_in_range_inputs_are_untouched_by_the_guards(rng):
    """The guards only act on absurd values: ordinary requests give the same torques
    as the unguarded formula (pinv) to the last bit."""
    from allocator.allocation.pinv import min_norm_torques

    allocator = Allocator(VEHICLE, "pinv", config=AllocatorConfig(null_space_gain=(0.0, 0.0)))
    for _ in range(50):
        steer, wrench = rng.uniform(-np.pi, np.pi, 4), rng.normal(size=3) * 20
        np.testing.assert_array_equal(
            allocator.allocate(wrench, steer).torques,
            min_norm_torques(VEHICLE.jacobian(steer), wrench),
        )


# ---------------------------------------------------------------- end to end: Controller.step

CONTROLLERS = {}


def controller(mode):
    if mode not in CONTROLLERS:
        CONTROLLERS[mode] = Controller(VEHICLE, mode)
    return CONTROLLERS[mode]


frames = st.tuples(
    vectors(8, st.one_of(st.floats(-1e6, 1e6), special.filter(lambda v: abs(v) < 1e6))),
    vectors(
        8,
        st.one_of(
            st.floats(-MAX_JOINT_RATE, MAX_JOINT_RATE),
            st.sampled_from([0.0, MAX_JOINT_RATE, -MAX_JOINT_RATE]),
        ),
    ),
    st.one_of(st.floats(MIN_PERIOD, MAX_PERIOD), st.sampled_from([MIN_PERIOD, 1e-3, MAX_PERIOD])),
)
references = st.builds(Reference, vectors(3), vectors(3), vectors(3))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("mode", CONTROLLER_MODES)
@settings(PROFILE, max_examples=40)
@given(
    steps=st.lists(st.tuples(frames, references), min_size=1, max_size=3),
    start=vectors(3, st.floats(-1e6, 1e6)),
)
def test_every_controller_period_gives_safe_torques(mode, steps, start):
    """Any frame and reference that Controller.step accepts (finite; rates and period
    in range; reference values up to the largest float) gives safe torques."""
    control = controller(mode)
    control.reset(start)
    for (q, qdot, dt), reference in steps:
        out = control.step(q, qdot, dt, reference)
        assert_safe(out.allocation, VEHICLE)
        np.testing.assert_array_equal(out.torques, out.allocation.torques)
        assert np.isfinite(out.pose).all() and np.isfinite(out.twist).all()
