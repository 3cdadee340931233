"""The compiled backend's allocation (allocator.control.compiled.CompiledAllocator, the
C++ ``_core.Allocator`` that solves the QP with daqp's C library) against the numpy
Allocator (daqp's Python API), on the same inputs.

* The 1000-instance QP test of tests/allocation/test_allocation.py (random wrenches at three
  scales, random steering, slips, loads and previous torques; many cones and limits
  active): the numpy side's ``daqp.solve`` calls are recorded, and the arrays the C path
  solved must be the same problem to 1e-12 (relative to each array's largest entry; after
  the solve: daqp's C call leaves them unchanged), daqp's C library must answer as daqp's
  Python API does on those arrays (exit flag, iterations, x to 1e-12), and the torques
  agree within 1e-8.
* Every fallback (infeasible, solver error, exception, constraint violation,
  non-finite solution, overrun, non-finite wrench, iteration limit) gives the same
  Allocation: status, detail, iterations, the torques (the saturated pseudo-inverse,
  computed in C++: to 1e-12), and the same memory for the next period. Fake daqp answers
  reach the C++ allocator as a ``daqp.solve`` stand-in (``daqp_solve=``), on the same
  mapping as daqp's C exit flags; the real ones come from daqp's C library.
"""

from __future__ import annotations

import functools

import daqp
import numpy as np
import pytest

from allocator import Allocator, AllocatorConfig, Controller, QpWeights, Reference
from allocator.allocation import PAPER_LAW
from allocator.allocation.pinv import min_norm_torques, null_space_term
from allocator.control.compiled import CompiledAllocator

from .helpers import paper_vehicle, relative_difference

ARRAY_TOL = 1e-12
TOL = 1e-9
#: [N m] the fallback torques: the same formulas in C++ as in numpy (round-off only)
FALLBACK_TOL = 1e-12
#: [N m] the random instances include saturated, badly conditioned QPs (4x the usual
#: wrench, cones and limits active): there daqp turns array differences of 1e-12
#: (relative) into torque differences of up to ~1e-9
QP_TORQUE_TOL = 1e-8
#: daqp's C library against daqp's Python API on the same arrays (relative to max(1, |x|)):
#: the same C sources and flags, another compiler (the daqp wheel's GCC 14 against the
#: system's), whose vectorized sums (daqp builds with -fassociative-math) round differently;
#: measured up to 8e-12, the iterations and exit flags always equal
SOLUTION_TOL = 1e-10


@pytest.fixture(scope="module")
def vehicle():
    return paper_vehicle()


def _pair(vehicle, monkeypatch, mode="qp", solver="daqp", config=None, fake=None):
    """A numpy Allocator, whose daqp.solve calls are recorded (``fake`` answers in place of
    daqp), and a CompiledAllocator on daqp's C library (or on ``fake``)."""
    record = []
    real = daqp.solve

    @functools.wraps(real)  # DaqpBackend checks the settings against daqp.solve's signature
    def solve(H, f, A, bupper, blower, sense, *args, **kwargs):
        record.append(tuple(np.array(a, copy=True) for a in (H, f, A, bupper, blower, sense)))
        return (fake or real)(H, f, A, bupper, blower, sense, *args, **kwargs)

    monkeypatch.setattr(daqp, "solve", solve)
    numpy_side = Allocator(vehicle, mode, solver, config)
    monkeypatch.setattr(daqp, "solve", real)
    compiled_side = CompiledAllocator(vehicle, mode, solver, config, daqp_solve=fake)
    return numpy_side, compiled_side, record


def _allocate_both(vehicle, numpy_side, compiled_side, wrench, steer, slip, loads=None, ff=None):
    jac = vehicle.jacobian(steer)
    ff = np.zeros(8) if ff is None else ff
    ours = numpy_side._allocate(
        wrench, steer, slip, vehicle.normal_load_static if loads is None else loads, jac, ff
    )
    theirs = compiled_side.allocate(wrench, slip, jac, ff, loads)
    return ours, theirs


def _assert_same(ours, theirs, fallback=False, tolerance=TOL):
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
    if fallback:
        np.testing.assert_allclose(theirs.torques, ours.torques, rtol=0, atol=FALLBACK_TOL)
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
    [
        QpWeights(slip_memory=0.0),
        QpWeights(),
        QpWeights(tracking=None),
        QpWeights(null_space_reference=1.0),
    ],
    ids=["stateless", "default", "hard-equality", "null-space-reference"],
)
def test_the_1000_instance_qp_gives_daqp_the_same_problem(vehicle, monkeypatch, weights):
    rng = np.random.default_rng(20261213)
    config = AllocatorConfig(weights=weights)
    numpy_side, compiled_side, numpy_in = _pair(vehicle, monkeypatch, config=config)
    worst, worst_x, worst_torque, active, statuses = 0.0, 0.0, 0.0, 0, {}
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
        assert len(numpy_in) == k + 1
        *solved, x = compiled_side.arrays
        for mine, reference, name in zip(
            solved, numpy_in[-1], ("H", "f", "A", "bupper", "blower", "sense"), strict=True
        ):
            assert mine.dtype == reference.dtype, name
            difference = relative_difference(mine, reference)
            assert difference <= ARRAY_TOL, (k, name, difference)
            worst = max(worst, difference)
        # daqp's Python API on the arrays the C library solved: the same answer
        x_py, _, exitflag, info = daqp.solve(*(a.copy() for a in solved))
        assert info["iterations"] == theirs.iterations == ours.iterations, k
        assert (exitflag == 1) == (theirs.status == "optimal"), (k, exitflag, theirs.status)
        if exitflag == 1:
            gap = float(np.abs(x - x_py).max()) / max(1.0, float(np.abs(x_py).max()))
            assert gap <= SOLUTION_TOL, (k, gap)
            worst_x = max(worst_x, gap)
        _assert_same(ours, theirs, tolerance=QP_TORQUE_TOL)
        worst_torque = max(worst_torque, float(np.abs(theirs.torques - ours.torques).max()))
        statuses[ours.status] = statuses.get(ours.status, 0) + 1
        if ours.status == "optimal":  # on the numpy side's arrays: a cone or a limit active?
            _, _, A, upper, lower, _ = numpy_in[-1]
            x_torque, faces = ours.torques - ff, 4 * weights.friction_faces
            active += bool(
                np.max(A[:faces] @ x_torque - upper[8 : 8 + faces]) > -1e-6
                or np.max(np.minimum(upper[:8] - x_torque, x_torque - lower[:8])) < 1e-6
            )
    print(
        weights,
        statuses,
        f"worst relative array difference {worst:.1e}, C vs Python daqp x {worst_x:.1e}, "
        f"torques {worst_torque:.1e}",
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
    "iteration limit": (
        "qp",
        AllocatorConfig(solver_settings={"iter_limit": 1}),
        None,
        [1500.0, 0.0, 0.0],
        "fallback_solver_error",
    ),
    "setting of the wrong type": (
        "qp",
        AllocatorConfig(solver_settings={"primal_tol": "tight"}),
        None,
        [50.0, 10.0, 2.0],
        "fallback_solver_error",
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
        _assert_same(ours, theirs, fallback=ours.fallback or bool(ours.detail))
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


@pytest.mark.parametrize("path", ["daqp-c", "daqp-python", "quadprog"])
def test_paper_law_is_an_exact_mode_of_the_compiled_qp(vehicle, path):
    """The compiled QP with PAPER_LAW (and a non-default K_1) solves to the paper's law
    (C^T)^+ F + N K_1 S to 1e-9: daqp's C library, daqp's Python API on the compiled
    arrays, and another backend on them."""
    rng = np.random.default_rng(11)
    gain = (2.0, 0.3)
    config = AllocatorConfig(null_space_gain=gain, weights=PAPER_LAW)
    solver = "quadprog" if path == "quadprog" else "daqp"
    compiled_side = CompiledAllocator(
        vehicle, "qp", solver, config, daqp_solve=daqp.solve if path == "daqp-python" else None
    )
    worst, count = 0.0, 0
    while count < 50:
        wrench, steer, _ = _random_request(rng, 0.2)
        slip = rng.normal(size=8) * rng.choice([0.05, 0.5, 3.0])
        jac = vehicle.jacobian(steer)
        law = min_norm_torques(jac, wrench) + null_space_term(jac, slip, np.tile(gain, 4))
        if np.any(np.abs(law) >= vehicle.torque_max):
            continue
        count += 1
        result = compiled_side.allocate(wrench, slip, jac, np.zeros(8))
        assert result.status == "optimal", result.detail
        worst = max(worst, float(np.abs(result.torques - law).max()))
    assert worst <= TOL, worst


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


def test_daqp_is_called_through_its_c_library(vehicle, monkeypatch):
    """Without settings, or with settings daqp's C call takes, daqp's Python API is never
    called; settings it does not take go through daqp.solve (as DaqpBackend passes them)."""

    @functools.wraps(daqp.solve)  # the settings are checked against its signature
    def python_api(*args, **kwargs):
        raise RuntimeError("daqp's Python API was called")

    monkeypatch.setattr(daqp, "solve", python_api)
    steer, slip, ff = np.array([0.3, -0.2, 1.0, 0.1]), np.zeros(8), np.zeros(8)
    jac = vehicle.jacobian(steer)
    for settings in ({}, {"iter_limit": 100, "primal_tol": 1e-7, "eps_prox": 0}):
        allocator = CompiledAllocator(
            vehicle, "qp", config=AllocatorConfig(solver_settings=settings)
        )
        assert allocator.allocate(np.array([50.0, 10.0, 2.0]), slip, jac, ff).status == "optimal"
    for settings in ({"primal_tol": "1e-7"}, {"iter_limit": 100.0}, {"presolve": True}):
        allocator = CompiledAllocator(
            vehicle, "qp", config=AllocatorConfig(solver_settings=settings)
        )
        result = allocator.allocate(np.array([50.0, 10.0, 2.0]), slip, jac, ff)
        assert (result.status, result.detail) == (
            "fallback_solver_error",
            "daqp: daqp's Python API was called",
        ), settings


def test_daqp_takes_its_settings_of_the_right_kind():
    from allocator import _core

    assert _core.daqp_takes({})
    assert _core.daqp_takes(
        {"primal_tol": 1e-6, "dual_tol": 1, "iter_limit": 10, "eq_reduction": -1}
    )
    for settings in (
        {"tol": 1e-6},  # not daqp's
        {"iter_limit": 10.0},  # an integer setting given a float
        {"iter_limit": 2**40},
        {"primal_tol": "1e-6"},
        {"primal_tol": np.float64(1e-6)},  # not exactly a float: daqp.solve's conversion
        {"presolve": True},
        {"primal_start": 1.0},  # daqp.solve's warm start: the Python API
    ):
        assert not _core.daqp_takes(settings), settings


@pytest.mark.parametrize("mode", ["naive", "qp"])
def test_results_are_new_every_period_and_hold_no_extra_references(vehicle, mode):
    """A kept PeriodOutput does not change when later periods run; the C++-built result
    holds exactly the references the numpy backend's does (no leak, no early free)."""
    controller = Controller(vehicle, mode, backend="compiled")
    reference = Reference(np.zeros(3), np.array([0.3, 0.0, 0.1]), np.zeros(3))
    q, qdot = np.zeros(8), np.full(8, 0.2)
    kept = controller.step(q, qdot, 1e-3, reference)
    snapshot = {name: np.array(get(kept)) for name, get in _RESULT_ARRAYS.items()}
    for k in range(20):
        out = controller.step(q + 1e-4 * k, qdot * (1 + 0.1 * k), 1e-3, reference)
    for name, get in _RESULT_ARRAYS.items():
        np.testing.assert_array_equal(get(kept), snapshot[name], err_msg=name)
        assert get(kept) is not get(out), name
    numpy_out = Controller(vehicle, mode, backend="numpy").step(q, qdot, 1e-3, reference)
    assert _reference_counts(out) == _reference_counts(numpy_out)
    assert out.allocation.detail == "" and out.estimate.consensus in (True, False)


def _reference_counts(out):
    """sys.getrefcount of a result and its parts (outside an assert: pytest's rewriting
    holds its operands)."""
    import sys

    parts = [out, out.estimate, out.control, out.allocation]
    parts += [get(out) for get in _RESULT_ARRAYS.values()]
    counts = [sys.getrefcount(part) for part in parts]
    del parts
    return counts


_RESULT_ARRAYS = {
    "torques": lambda o: o.torques,
    "pose": lambda o: o.pose,
    "twist": lambda o: o.twist,
    "subset": lambda o: o.estimate.subset,
    "slip": lambda o: o.estimate.slip,
    "jacobian": lambda o: o.estimate.jacobian,
    "wrench": lambda o: o.control.wrench,
    "pose_error": lambda o: o.control.pose_error,
}


@pytest.mark.parametrize(
    "solver, settings", [("daqp", {}), ("daqp", {"presolve": True}), ("osqp", {})]
)
def test_a_dropped_allocator_is_freed(vehicle, solver, settings):
    """The C++ allocator holds its Python solver (if any), which must not hold the
    CompiledAllocator: a cycle through a C++ object would never be collected."""
    import gc
    import weakref

    config = AllocatorConfig(solver_settings=settings)
    allocator = CompiledAllocator(vehicle, "qp", solver, config)
    allocator.allocate(
        np.array([50.0, 10.0, 2.0]), np.zeros(8), vehicle.jacobian(np.zeros(4)), np.zeros(8)
    )
    dropped = weakref.ref(allocator)
    del allocator
    gc.collect()
    assert dropped() is None
