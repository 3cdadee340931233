"""The control period on the compiled kernels of ``allocator._core`` (C++): the
``compiled`` backend of :class:`~allocator.control.controller.Controller`.

The numpy implementation (``SlipEstimator``, ``ComputedTorqueLaw``, ``Allocator``) is
the reference; this module runs the same arithmetic and returns the same
:class:`~allocator.control.period.PeriodOutput`, field for field and type for type,
equal up to round-off (tests/compiled/). A period is one call into C++
(``_core.Period.step``, src/core/period.cpp):

1. the input checks' fast path: float64 arrays of the right shape, finite, in range;
   anything else declines before any state changes, and the Python checks
   (:func:`~allocator.control.period.checked_frame`) convert it or raise the same typed
   errors as the numpy backend;
2. the estimator update (``_core.Estimator``, which holds the window and the pose), the
   naive odometry, the law (``_core.Law``, closed-form dynamics);
3. the allocation (``_core.Allocator``, :class:`CompiledAllocator`): the inputs bounded as
   ``Allocator._sanitize`` does, then the pinv kernel, or the QP built in place and solved
   by daqp's C library (built from daqp's PyPI source package, CMakeLists.txt), with the
   numpy path's checks and fallbacks (the saturated pseudo-inverse, reported);
4. the result: its arrays new (a caller may keep a result while later periods run), its
   named tuples built in C++.

Another QP backend, daqp settings that daqp's C call does not take, or a daqp.solve
stand-in (tests) are Python functions the C++ allocator calls on the same arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

import allocator._core as _core
from allocator.allocation import (
    Allocation,
    AllocationMode,
    AllocationStatus,
    AllocatorConfig,
    QpProblem,
    make_backend,
)
from allocator.allocation.backends import QpBackend, SolveStatus
from allocator.control.law import ControlOutput
from allocator.control.modes import ControllerMode
from allocator.control.period import MAX_JOINT_RATE, PeriodOutput, checked_frame
from allocator.control.reference import Gains, Reference
from allocator.estimation.estimator import Estimate, EstimatorConfig
from allocator.estimation.friction import FrictionEstimate, FrictionEstimator
from allocator.model.kinematics import N_JOINTS
from allocator.model.vehicle import Vehicle
from allocator.validation import MAX_PERIOD, MIN_PERIOD, as_vector

NAIVE, PD, PINV, QP = (
    ControllerMode.NAIVE,
    ControllerMode.PD,
    ControllerMode.PINV,
    ControllerMode.QP,
)
PINV_ALLOCATION, QP_ALLOCATION = AllocationMode.PINV, AllocationMode.QP

# the classes the C++ period builds its results of, and the statuses in its order
_core.register_results(
    PeriodOutput,
    Estimate,
    ControlOutput,
    Allocation,
    (
        AllocationStatus.OPTIMAL,
        AllocationStatus.OK,
        AllocationStatus.SATURATED,
        AllocationStatus.FALLBACK_INFEASIBLE,
        AllocationStatus.FALLBACK_SOLVER_ERROR,
        AllocationStatus.FALLBACK_OVERRUN,
    ),
    FrictionEstimate,
)

#: what a Python solver of ``_core.Allocator`` answers: (kind, iterations, detail), kind
#: 0 optimal (x written), 1 infeasible, 2 error, 3 optimal without a usable x
OPTIMAL_ANSWER, INFEASIBLE_ANSWER, ERROR_ANSWER, NO_SOLUTION_ANSWER = 0, 1, 2, 3


class CompiledEstimator:
    """``_core.Estimator`` behind :class:`~allocator.estimation.estimator.SlipEstimator`'s
    ``reset`` and ``pose`` (checked like the numpy estimator's).

    Attributes:
        core: the ``_core.Estimator`` (window, pose).
        config: its :class:`EstimatorConfig`.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        config: EstimatorConfig | None = None,
        pose: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        self.vehicle = vehicle
        self.config = config or EstimatorConfig()
        self.core = _core.Estimator(vehicle, self.config, as_vector("pose", pose, 3))

    @property
    def pose(self) -> NDArray[np.float64]:
        """(3,) the integrated pose (x, y, psi) in W [m, m, rad] (a copy)."""
        return self.core.pose

    def reset(self, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Restart at ``pose`` (x, y, psi) [m, m, rad] in W, forgetting past frames.

        Raises:
            InputError: naming ``pose``; nothing changes.
        """
        self.core.reset(as_vector("pose", pose, 3))

    def distrust(self, wheels: ArrayLike) -> None:
        """:meth:`SlipEstimator.distrust`: from the next frame the joints of ``wheels`` (4,)
        bool rank as held ones (docs/estimator.md, eq. N8)."""
        self.core.distrust(np.ascontiguousarray(wheels, dtype=bool).reshape(4))


class CompiledFriction:
    """``_core.FrictionEstimator`` behind the numpy ``FrictionEstimator``'s
    ``reset``, ``mu`` and ``config``: the same constants and settings, run by the C++ period.

    Attributes:
        core: the ``_core.FrictionEstimator`` (observer, estimate).
        reference: the numpy estimator whose constants it took.
    """

    def __init__(self, vehicle: Vehicle, reference: FrictionEstimator) -> None:
        self.reference = reference
        self.config = reference.config
        self.mu_nominal = reference.mu_nominal
        self.core = _core.FrictionEstimator(vehicle, reference)

    @property
    def mu(self) -> NDArray[np.float64]:
        """(4,) the current estimate mu_i [-] (a copy)."""
        mu: NDArray[np.float64] = self.core.mu
        return mu

    def reset(self) -> None:
        """Forget every period: the estimate back at the nominal mu, the observer at rest."""
        self.core.reset()


class CompiledAllocator:
    """``Allocator._allocate`` on the kernels (``_core.Allocator``), for one mode.

    Args:
        vehicle: the vehicle description.
        mode: "pinv" or "qp" (as :class:`~allocator.allocation.Allocator`).
        solver: QP backend of the qp mode. daqp is daqp's C library, called from C++ on the
            QP arrays with the config's ``solver_settings`` (those its C call takes; other
            settings go through daqp's Python API, as ``DaqpBackend`` passes them); another
            backend gets the arrays as a :class:`QpProblem`.
        config: further options (:class:`AllocatorConfig`).
        daqp_solve: a function called as ``daqp.solve`` in place of daqp's C library
            (tests: a recorder or a fake answer).

    Raises:
        UnknownSolverError, InputError: a bad solver or solver setting (as ``Allocator``).

    Attributes:
        torque_prev: (8,) the allocated torques of the last period [N m] (without the
            feedforward): the smoothing term's memory, shared with the C++ allocator.
        arrays: the qp mode's (H, f, A, bupper, blower, sense, x), shared with the C++
            allocator: the QP of the last period as daqp gets it, and its answer.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        mode: str,
        solver: str = "daqp",
        config: AllocatorConfig | None = None,
        daqp_solve: Callable[..., Any] | None = None,
    ) -> None:
        self.vehicle, self.mode = vehicle, AllocationMode(mode)
        self.config = config or AllocatorConfig()
        self.limits = vehicle.torque_max
        self.torque_prev = np.zeros(N_JOINTS)
        self.backend: QpBackend | None = None
        self.solver = "numpy"
        self.arrays: tuple[NDArray[Any], ...] | None = None
        builder: Any = None  # _core.QpBuilder (no stub)
        solve: Callable[[], tuple[int, int, str]] | None = None
        discard: Callable[[], None] | None = None
        settings = self.config.solver_settings
        if self.mode == QP_ALLOCATION:
            self.backend = make_backend(solver, **settings)  # checks both
            self.solver = solver
            builder = _core.QpBuilder(
                vehicle, self.config.weights, self.config.mu, self.config.null_space_gain
            )
            rows, bounds = builder.rows, builder.bounds
            self.arrays = (
                np.empty((N_JOINTS, N_JOINTS)),
                np.empty(N_JOINTS),
                np.empty((rows, N_JOINTS)),
                np.empty(bounds),
                np.empty(bounds),
                np.empty(bounds, dtype=np.int32),
                np.empty(N_JOINTS),
            )
            # the solver functions hold the arrays and the backend, not self: the C++
            # allocator holds them, and a cycle through it would never be collected
            if solver != "daqp":
                solve = _backend_solver(
                    self.backend, self.arrays, self.torque_prev, builder.inequalities
                )
                discard = getattr(self.backend, "discard", None)
            elif daqp_solve is not None or not _core.daqp_takes(dict(settings)):
                if daqp_solve is None:
                    import daqp

                    daqp_solve = daqp.solve
                solve = _daqp_python_solver(daqp_solve, self.arrays, dict(settings))
        self.core = _core.Allocator(
            vehicle,
            _core.Pinv(vehicle, self.config.null_space_gain),
            builder,
            self.torque_prev,
            self.arrays,
            self.config.time_budget,
            self.config.violation_tolerance,
            self.mode,
            self.solver,
            solve,
            discard,
            dict(settings) if solve is None and self.mode == QP_ALLOCATION else {},
        )

    def reset(self) -> None:
        """Forget the previous torques (smoothing term) and the remembered slip."""
        self.core.reset()

    def allocate(
        self,
        wrench: NDArray[np.float64],
        slip: NDArray[np.float64],
        jac: NDArray[np.float64],
        feedforward: NDArray[np.float64],
        normal_load: NDArray[np.float64] | None = None,
    ) -> Allocation:
        """Motor torques for one period, as ``Allocator._allocate``: wrench F (3,)
        [N, N, N m], slip ratios (8,) [-], C (8, 3), feedforward (8,) [N m] and the wheel
        normal loads (4,) [N] (None: the static ones), float64 arrays from the law and
        the estimator, values unchecked."""
        allocation: Allocation = self.core.allocate(jac, wrench, slip, feedforward, normal_load)
        return allocation


Arrays = tuple[NDArray[Any], ...]


def _daqp_python_solver(
    daqp_solve: Callable[..., Any], arrays: Arrays, settings: dict[str, Any]
) -> Callable[[], tuple[int, int, str]]:
    """daqp's Python API (or a stand-in) on the shared arrays (H, f, A, bupper, blower,
    sense, x), with DaqpBackend's statuses and details."""
    H, f, A, upper, lower, sense, x = arrays

    def solve() -> tuple[int, int, str]:
        try:
            solution, _, exitflag, info = daqp_solve(
                H, f, A, upper, lower, sense.copy(), **settings
            )
        except Exception as exc:  # e.g. a setting of the wrong type: a status, not a raise
            return ERROR_ANSWER, -1, f"daqp: {exc}"
        iterations = int(info.get("iterations", -1))
        if exitflag != 1:
            kind = INFEASIBLE_ANSWER if exitflag == -1 else ERROR_ANSWER
            return kind, iterations, f"daqp exitflag {exitflag}"
        return _answer(solution, iterations, x)

    return solve


def _backend_solver(
    backend: QpBackend, arrays: Arrays, torque_prev: NDArray[np.float64], inequalities: int
) -> Callable[[], tuple[int, int, str]]:
    """Another QP backend on the shared arrays, as a :class:`QpProblem` (copies: the arrays
    are refilled), warm-started from the previous torques."""
    H, f, A, upper, lower, _, x = arrays
    n, rows = N_JOINTS, inequalities

    def solve() -> tuple[int, int, str]:
        problem = QpProblem(
            H.copy(),
            f.copy(),
            A[:rows].copy(),
            upper[n : n + rows].copy(),
            A[rows:].copy(),
            upper[n + rows :].copy(),
            lower[:n].copy(),
            upper[:n].copy(),
        )
        solution = backend.solve(problem, torque_prev.copy())
        if solution.status != SolveStatus.OPTIMAL:
            infeasible = solution.status == SolveStatus.INFEASIBLE
            kind = INFEASIBLE_ANSWER if infeasible else ERROR_ANSWER
            return kind, solution.iterations, solution.detail
        return _answer(solution.x, solution.iterations, x)

    return solve


def _answer(solution: Any, iterations: int, x: NDArray[np.float64]) -> tuple[int, int, str]:
    """An optimal answer: written into x if it is an (8,) vector."""
    if solution is None:
        return NO_SOLUTION_ANSWER, iterations, ""
    solution = np.asarray(solution, dtype=float)
    if solution.shape != (N_JOINTS,):
        return NO_SOLUTION_ANSWER, iterations, ""
    x[:] = solution
    return OPTIMAL_ANSWER, iterations, ""


class CompiledPeriod:
    """What a compiled :class:`~allocator.control.controller.Controller` runs: the
    estimator, the law and the allocator of the current mode as one ``_core.Period``
    (``core``; its ``step_profiled`` times the stages, bench/bench_controller.py).

    Args:
        vehicle: the vehicle description.
        estimator: estimator settings (None: defaults).
        friction_compensation: add ``M_f(qdot)`` to the torques as a feedforward.
        pose: initial pose (x, y, psi) in W.
        friction: the numpy friction estimator whose constants and settings the compiled
            one takes (None: the defaults').
    """

    def __init__(
        self,
        vehicle: Vehicle,
        estimator: EstimatorConfig | None = None,
        friction_compensation: bool = True,
        pose: ArrayLike = (0.0, 0.0, 0.0),
        friction: FrictionEstimator | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.friction_compensation = friction_compensation
        self.friction = CompiledFriction(vehicle, friction or FrictionEstimator(vehicle))
        self.estimator = CompiledEstimator(vehicle, estimator, pose)

    def switch(
        self, mode: str, gains: Gains | None, allocator: AllocatorConfig | None, solver: str
    ) -> CompiledAllocator:
        """Law and allocator of ``mode`` (one of :data:`CONTROLLER_MODES`) from the next
        period; returns the new allocator. The estimator carries over.

        Raises:
            UnknownSolverError, InputError: naming the bad value; nothing changes.
        """
        allocator = allocator or AllocatorConfig()
        if mode in (NAIVE, PD):
            allocator = replace(allocator, null_space_gain=(0.0, 0.0))
        new_allocator = CompiledAllocator(
            self.vehicle, QP_ALLOCATION if mode == QP else PINV_ALLOCATION, solver, allocator
        )
        law = _core.Law(self.vehicle, gains or Gains(), self.friction_compensation)
        mu_pyramid = self.vehicle.mu if allocator.mu is None else allocator.mu
        period = _core.Period(
            self.estimator.core,
            law,
            new_allocator.core,
            mode == NAIVE,
            mode in (PINV, QP),
            MAX_JOINT_RATE,
            MIN_PERIOD,
            MAX_PERIOD,
            self.friction.core,
            mode == QP and self.friction.config.use_in_qp,
            float(mu_pyramid),
        )
        self.allocator, self.mode, self.core = new_allocator, mode, period
        self._step = period.step
        return new_allocator

    def step(
        self,
        q: ArrayLike,
        qdot: ArrayLike,
        dt: float,
        reference: Reference,
        naive_pose: NDArray[np.float64],
    ) -> PeriodOutput:
        """:meth:`Controller.step <allocator.control.controller.Controller.step>`;
        ``naive_pose`` (3,) is the naive odometry's pose, advanced in place.

        Raises:
            InputError: naming the argument; nothing changes.
        """
        out: PeriodOutput | None = self._step(q, qdot, dt, reference, naive_pose)
        if out is None:  # not the fast path: the Python checks convert or raise
            q, qdot, dt, reference = checked_frame(q, qdot, dt, reference)
            contiguous = np.ascontiguousarray
            out = self._step(
                contiguous(q),
                contiguous(qdot),
                dt,
                Reference(*(contiguous(a) for a in reference)),
                naive_pose,
            )
            if out is None:
                raise RuntimeError("allocator._core.Period declined a checked frame")
        return out
