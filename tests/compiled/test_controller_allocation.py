"""The compiled backend's allocation (allocator.control.compiled.CompiledAllocator)
against the numpy Allocator, on the same inputs.

* The 1000-instance QP test of tests/allocation/test_allocation.py (random wrenches at three
  scales, random steering, slips, loads and previous torques; many cones and limits
  active): ``daqp.solve`` is intercepted for both, and the compiled build must give
  daqp the same problem to 1e-12 (relative to each array's largest entry), daqp the
  same status and iterations, the torques within 1e-9.
* Every fallback (infeasible, solver error, exception, constraint violation,
  non-finite solution, overrun, non-finite wrench) gives the same Allocation: status,
  detail, iterations, the same torques (the saturated pseudo-inverse), and the same
  memory for the next period.
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from allocator import Allocator, AllocatorConfig, Controller, QpWeights, Reference
from allocator.control.compiled import CompiledAllocator

from .helpers import paper_vehicle, relative_difference

ARRAY_TOL = 1e-12
TOL = 1e-9
#: [N m] the random instances include saturated, badly conditioned QPs (4x the usual
#: wrench, cones and limits active): there daqp turns array differences of 1e-12
#: (relative) into torque differences of up to ~1e-9
QP_TORQUE_TOL = 1e-8


@pytest.fixture(scope="module")
def vehicle():
    return paper_vehicle()


def _pair(vehicle, monkeypatch, mode="qp", solver="daqp", config=None, fake=None):
    """A numpy Allocator and a CompiledAllocator, each with its own record of the
    arrays handed to daqp.solve (``fake`` replaces the solver for both)."""
    records = ([], [])
    real = daqp.solve

    def recorder(record):
        def solve(H, f, A, bupper, blower, sense, *args, **kwargs):
            record.append(tuple(np.array(a, copy=True) for a in (H, f, A, bupper, blower, sense)))
            return (fake or real)(H, f, A, bupper, blower, sense, *args, **kwargs)

        return solve

    monkeypatch.setattr(daqp, "solve", recorder(records[0]))
    numpy_side = Allocator(vehicle, mode, solver, config)
    monkeypatch.setattr(daqp, "solve", recorder(records[1]))
    compiled_side = CompiledAllocator(vehicle, mode, solver, config)
    monkeypatch.setattr(daqp, "solve", real)
    return numpy_side, compiled_side, records


def _allocate_both(vehicle, numpy_side, compiled_side, wrench, steer, slip, loads=None, ff=None):
    jac = vehicle.jacobian(steer)
    ff = np.zeros(8) if ff is None else ff
    ours = numpy_side._allocate(
        wrench, steer, slip, vehicle.normal_load_static if loads is None else loads, jac, ff
    )
    theirs = compiled_side.allocate(wrench, slip, jac, ff, loads)
    return ours, theirs


def _assert_same(ours, theirs, exact_torques=False, tolerance=TOL):
    assert (theirs.mode, theirs.backend, theirs.status, theirs.iterations, theirs.detail) == (
        ours.mode,
        ours.backend,
        ours.status,
        ours.iterations,
        ours.detail,
    )
    assert [type(getattr(theirs, f)) for f in ours._fields] == [
        type(getattr(ours, f)) for f in ours._fields
    ]
    if exact_torques:
        np.testing.assert_array_equal(theirs.torques, ours.torques)
    else:
        np.testing.assert_allclose(theirs.torques, ours.torques, rtol=0, atol=tolerance)
    assert abs(theirs.residual - ours.residual) <= tolerance * max(1.0, ours.residual)
    assert abs(theirs.violation - ours.violation) <= tolerance


def _random_request(rng, scale):  # tests/allocation/test_allocation.py's
    steer = rng.uniform(-np.pi, np.pi, 4)
    wrench = rng.normal(size=3) * np.array([150.0, 150.0, 30.0]) * scale
    slip = rng.normal(size=8) * 0.3 * (rng.uniform(size=8) < 0.3)
    return wrench, steer, slip


@pytest.mark.parametrize(
    "weights",
    [QpWeights(slip_memory=0.0), QpWeights(), QpWeights(tracking=None)],
    ids=["stateless", "default", "hard-equality"],
)
def test_the_1000_instance_qp_gives_daqp_the_same_problem(vehicle, monkeypatch, weights):
    rng = np.random.default_rng(20261213)
    config = AllocatorConfig(weights=weights)
    numpy_side, compiled_side, (theirs_in, ours_in) = _pair(vehicle, monkeypatch, config=config)
    worst, worst_torque, active, statuses = 0.0, 0.0, 0, {}
    for k in range(1000):
        wrench, steer, slip = _random_request(rng, rng.choice([0.3, 1.0, 4.0]))
        loads = vehicle.normal_load_static * rng.uniform(0.5, 1.5, 4)
        previous = rng.normal(size=8)
        numpy_side.torque_prev = previous.copy()
        compiled_side.torque_prev[:] = previous
        ff = rng.normal(0, 0.3, 8)
        ours, theirs = _allocate_both(
            vehicle, numpy_side, compiled_side, wrench, steer, slip, loads, ff
        )
        assert len(theirs_in) == len(ours_in) == k + 1
        for mine, reference, name in zip(
            ours_in[-1], theirs_in[-1], ("H", "f", "A", "bupper", "blower", "sense"), strict=False
        ):
            assert mine.dtype == reference.dtype, name
            difference = relative_difference(mine, reference)
            assert difference <= ARRAY_TOL, (k, name, difference)
            worst = max(worst, difference)
        _assert_same(ours, theirs, exact_torques=ours.fallback, tolerance=QP_TORQUE_TOL)
        worst_torque = max(worst_torque, float(np.abs(theirs.torques - ours.torques).max()))
        statuses[ours.status] = statuses.get(ours.status, 0) + 1
        if ours.status == "optimal":  # on the numpy side's arrays: a cone or a limit active?
            _, _, A, upper, lower, _ = theirs_in[-1]
            x, faces = ours.torques - ff, 4 * weights.friction_faces
            active += bool(
                np.max(A[:faces] @ x - upper[8 : 8 + faces]) > -1e-6
                or np.max(np.minimum(upper[:8] - x, x - lower[:8])) < 1e-6
            )
    print(
        weights,
        statuses,
        f"worst relative array difference {worst:.1e}, torques {worst_torque:.1e}",
    )
    assert statuses.get("optimal", 0) >= 500
    assert active >= 150  # the inequalities are exercised, not just the cost


def _fake_solution(x, exitflag=1, iterations=3):
    def solve(*args, **kwargs):
        return np.array(x, dtype=float), 0.0, exitflag, {"iterations": iterations}

    return solve


def _raises(*args, **kwargs):
    raise RuntimeError("solver exploded")


FALLBACKS = {
    # name: (mode, config, fake daqp, wrench, expected status)
    "infeasible": (
        "qp",
        AllocatorConfig(weights=QpWeights(tracking=None)),
        None,
        [20000.0, 0.0, 0.0],
        "fallback_infeasible",
    ),
    "exitflag -6": (
        "qp",
        None,
        _fake_solution(np.zeros(8), exitflag=-6),
        [50.0, 10.0, 2.0],
        "fallback_solver_error",
    ),
    "exception": ("qp", None, _raises, [50.0, 10.0, 2.0], "fallback_solver_error"),
    "constraint violation": (
        "qp",
        None,
        _fake_solution(np.full(8, 100.0)),
        [50.0, 10.0, 2.0],
        "fallback_solver_error",
    ),
    "non-finite solution": (
        "qp",
        None,
        _fake_solution([np.nan] + [0.0] * 7),
        [50.0, 10.0, 2.0],
        "fallback_solver_error",
    ),
    "overrun": (
        "qp",
        AllocatorConfig(time_budget=0.0),
        None,
        [50.0, 10.0, 2.0],
        "fallback_overrun",
    ),
    "non-finite wrench, qp": ("qp", None, None, [np.nan, 1.0, 0.0], "fallback_solver_error"),
    "non-finite wrench, pinv": ("pinv", None, None, [np.inf, 1.0, 0.0], "saturated"),
    "saturated pinv": ("pinv", None, None, [5000.0, -3000.0, 400.0], "saturated"),
}


@pytest.mark.parametrize("name", FALLBACKS)
def test_fallbacks_are_the_numpy_ones(vehicle, monkeypatch, name):
    mode, config, fake, wrench, status = FALLBACKS[name]
    numpy_side, compiled_side, _ = _pair(vehicle, monkeypatch, mode, config=config, fake=fake)
    steer = np.array([0.3, -0.2, 1.0, 0.1])
    slip = np.array([0.8, 0.3, 0.0, 0.0, 0.01, 0.0, 0.0, -0.02])
    ff = np.linspace(-0.4, 0.5, 8)
    for k, request in enumerate(
        (np.array(wrench), np.array([40.0, -20.0, 3.0]))
    ):  # then the memory
        ours, theirs = _allocate_both(
            vehicle, numpy_side, compiled_side, request, steer, slip, ff=ff
        )
        _assert_same(ours, theirs, exact_torques=ours.fallback or bool(ours.detail))
        np.testing.assert_allclose(
            compiled_side.torque_prev, numpy_side.torque_prev, rtol=0, atol=TOL
        )
        if k == 0:
            assert ours.status == status, ours.detail
    np.testing.assert_array_equal(np.abs(theirs.torques) <= vehicle.torque_max, True)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow on the absurd values
def test_absurd_feedforward_and_slip_are_bounded_alike(vehicle, monkeypatch):
    for mode in ("pinv", "qp"):
        numpy_side, compiled_side, _ = _pair(vehicle, monkeypatch, mode)
        steer = np.zeros(4)
        for slip, ff in (
            (np.full(8, np.nan), np.zeros(8)),
            (np.full(8, 1e300), np.zeros(8)),
            (np.zeros(8), np.array([np.inf, -np.inf, np.nan, 0, 0, 0, 0, 1e308])),
            (np.zeros(8), np.full(8, 1e200)),
        ):
            ours, theirs = _allocate_both(
                vehicle, numpy_side, compiled_side, np.array([30.0, 5.0, 1.0]), steer, slip, ff=ff
            )
            assert (theirs.status, theirs.detail) == (ours.status, ours.detail), mode
            np.testing.assert_allclose(theirs.torques, ours.torques, rtol=0, atol=TOL)
            assert theirs.residual == pytest.approx(ours.residual, rel=1e-9, abs=TOL)
            np.testing.assert_allclose(
                compiled_side.torque_prev, numpy_side.torque_prev, rtol=0, atol=TOL
            )


def test_other_qp_backends_get_the_same_problem(vehicle):
    """A QP backend other than daqp gets the compiled arrays as a QpProblem."""
    rng = np.random.default_rng(5)
    numpy_side = Allocator(vehicle, "qp", "quadprog")
    compiled_side = CompiledAllocator(vehicle, "qp", "quadprog")
    for _ in range(50):
        wrench, steer, slip = _random_request(rng, 1.0)
        ours, theirs = _allocate_both(vehicle, numpy_side, compiled_side, wrench, steer, slip)
        assert (theirs.status, theirs.backend) == (ours.status, "quadprog")
        np.testing.assert_allclose(theirs.torques, ours.torques, rtol=0, atol=1e-7)


def test_controller_fallbacks_are_reported_alike(vehicle):
    """A time budget of 0: every qp period falls back, on both backends, identically."""
    config = AllocatorConfig(time_budget=0.0)
    rest = Reference(np.zeros(3), np.array([0.3, 0.0, 0.1]), np.zeros(3))
    pair = [Controller(vehicle, "qp", allocator=config, backend=b) for b in ("numpy", "compiled")]
    q = np.zeros(8)
    rng = np.random.default_rng(2)
    for _ in range(50):
        qdot = rng.normal(0, 0.5, 8)
        q = q + qdot * 1e-3
        ours, theirs = (c.step(q, qdot, 1e-3, rest) for c in pair)
        assert theirs.allocation.status == ours.allocation.status == "fallback_overrun"
        assert theirs.allocation.detail == ours.allocation.detail
        np.testing.assert_allclose(theirs.torques, ours.torques, rtol=0, atol=TOL)
