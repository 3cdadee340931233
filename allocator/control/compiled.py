"""The control period on the compiled kernels of ``allocator._core`` (C++): the
``compiled`` backend of :class:`~allocator.control.controller.Controller`.

The numpy implementation (``SlipEstimator``, ``ComputedTorqueLaw``, ``Allocator``) is
the reference; this module runs the same arithmetic and returns the same
:class:`~allocator.control.period.PeriodOutput`, field for field and type for type,
equal up to round-off (tests/compiled/). One period:

1. the input checks' fast path (``_core.FrameCheck``: float64 arrays of the right
   shape, finite, in range); anything else goes through the Python checks, which
   convert or raise the same typed errors as the numpy backend;
2. the estimator update (``_core.Estimator``, which holds the window and the pose),
   the naive odometry, the law (``_core.Law``, closed-form dynamics);
3. the allocation (:class:`CompiledAllocator`): the inputs bounded as
   ``Allocator._sanitize`` does, then the pinv kernel, or the QP filled into
   preallocated arrays by ``_core.QpBuilder`` and solved by ``daqp.solve`` on them
   (another QP backend gets them as a :class:`~allocator.allocation.QpProblem`), with
   the numpy path's checks and fallbacks (the saturated pseudo-inverse, reported).

The kernels write into arrays; the only arrays allocated per period are the ones the
result hands out (a caller may keep a result while later periods run). The rare paths
(a non-finite wrench, a QP fallback) call the numpy functions themselves.
"""

from __future__ import annotations

import math
import time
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
from allocator.allocation.allocator import delivered_residual
from allocator.allocation.backends import QpBackend
from allocator.allocation.pinv import min_norm_torques, saturate
from allocator.control.law import ControlOutput
from allocator.control.modes import ControllerMode
from allocator.control.period import MAX_JOINT_RATE, PeriodOutput, checked_frame
from allocator.control.reference import Gains, Reference
from allocator.estimation.estimator import Estimate, EstimatorConfig
from allocator.model.kinematics import N_JOINTS
from allocator.model.vehicle import Vehicle
from allocator.validation import MAX_PERIOD, MIN_PERIOD, as_vector

NAIVE, PD, PINV, QP = (
    ControllerMode.NAIVE,
    ControllerMode.PD,
    ControllerMode.PINV,
    ControllerMode.QP,
)
OPTIMAL, OK, SATURATED = AllocationStatus.OPTIMAL, AllocationStatus.OK, AllocationStatus.SATURATED
FALLBACK_INFEASIBLE = AllocationStatus.FALLBACK_INFEASIBLE
FALLBACK_SOLVER_ERROR = AllocationStatus.FALLBACK_SOLVER_ERROR
FALLBACK_OVERRUN = AllocationStatus.FALLBACK_OVERRUN
PINV_ALLOCATION, QP_ALLOCATION = AllocationMode.PINV, AllocationMode.QP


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


class CompiledAllocator:
    """``Allocator._allocate`` on the kernels, for one mode.

    Args:
        vehicle: the vehicle description.
        mode: "pinv" or "qp" (as :class:`~allocator.allocation.Allocator`).
        solver: QP backend of the qp mode; daqp is called directly on the builder's
            arrays, another backend gets them as a :class:`QpProblem`.
        config: further options (:class:`AllocatorConfig`).

    Raises:
        UnknownSolverError, InputError: a bad solver or solver setting (as ``Allocator``).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        mode: str,
        solver: str = "daqp",
        config: AllocatorConfig | None = None,
    ) -> None:
        self.vehicle, self.mode = vehicle, AllocationMode(mode)
        self.config = config or AllocatorConfig()
        self.limits = vehicle.torque_max
        self._load = vehicle.normal_load_static
        self._pinv = _core.Pinv(vehicle, self.config.null_space_gain)
        self.torque_prev = np.zeros(N_JOINTS)  # allocated part, without feedforward
        self._wrench, self._slip, self._feedforward = (
            np.empty(3),
            np.empty(N_JOINTS),
            np.empty(N_JOINTS),
        )
        self.qp: Any = None  # the _core.QpBuilder of the qp mode (_core has no stub)
        self.backend: QpBackend | None = None
        self._daqp: Callable[..., Any] | None = None
        self.solver = "numpy"
        if mode == QP_ALLOCATION:
            self.backend = make_backend(solver, **self.config.solver_settings)  # checks both
            self.solver = solver
            if solver == "daqp":
                import daqp

                self._daqp = daqp.solve
            self.qp = _core.QpBuilder(vehicle, self.config.weights, self.config.mu)
            rows, bounds = self.qp.rows, self.qp.bounds
            self._H, self._f, self._A = (
                np.empty((N_JOINTS, N_JOINTS)),
                np.empty(N_JOINTS),
                np.empty((rows, N_JOINTS)),
            )
            self._upper, self._lower = np.empty(bounds), np.empty(bounds)
            self._sense = np.empty(bounds, dtype=np.int32)
        self.reset()

    def reset(self) -> None:
        """Forget the previous torques (smoothing term) and the remembered slip."""
        self.torque_prev[:] = 0.0
        if self.qp is not None:
            self.qp.reset()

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
        start = time.perf_counter()
        bounded, slip_bounded, ff = self._wrench, self._slip, self._feedforward
        if not _core.sanitize(wrench, slip, feedforward, bounded, slip_bounded, ff):
            # a non-finite wrench: nothing to allocate, the feedforward alone
            torques, _ = saturate(np.zeros(N_JOINTS), ff, self.limits)
            status = SATURATED if self.mode == PINV_ALLOCATION else FALLBACK_SOLVER_ERROR
            return self._result(
                torques,
                ff,
                jac,
                bounded,
                status,
                0,
                start,
                detail=f"non-finite wrench {wrench.tolist()}: no torque allocated",
            )
        if self.mode == PINV_ALLOCATION:
            torques = np.empty(N_JOINTS)
            # the kernel bounds its inputs itself, as the ones above
            scaled = self._pinv.allocate(jac, wrench, slip, feedforward, torques)
            return self._result(torques, ff, jac, bounded, SATURATED if scaled else OK, 0, start)
        return self._solve(
            jac,
            bounded,
            slip_bounded,
            ff,
            self._load if normal_load is None else normal_load,
            start,
        )

    def _solve(
        self,
        jac: NDArray[np.float64],
        wrench: NDArray[np.float64],
        slip: NDArray[np.float64],
        ff: NDArray[np.float64],
        normal_load: NDArray[np.float64],
        start: float,
    ) -> Allocation:
        H, f, A, upper, lower, sense = (
            self._H,
            self._f,
            self._A,
            self._upper,
            self._lower,
            self._sense,
        )
        self.qp.build(
            jac, wrench, slip, normal_load, self.torque_prev, ff, H, f, A, upper, lower, sense
        )
        x, fail, iterations = self._run_solver()
        violation = 0.0
        if fail is None:
            if x is None or x.shape != (N_JOINTS,):
                fail = (FALLBACK_SOLVER_ERROR, "non-finite solution")
            else:
                violation = self.qp.violation(x, A, upper, lower)
                budget = self.config.time_budget
                if math.isnan(violation):
                    fail = (FALLBACK_SOLVER_ERROR, "non-finite solution")
                elif violation > self.config.violation_tolerance:
                    fail = (FALLBACK_SOLVER_ERROR, f"constraint violation {violation:.3g}")
                elif budget is not None and time.perf_counter() - start > budget:
                    fail = (FALLBACK_OVERRUN, f"solve exceeded {budget * 1e6:.0f} us")
        if fail is not None:
            backend = self.backend
            if fail[0] != FALLBACK_OVERRUN and backend is not None and hasattr(backend, "discard"):
                backend.discard()  # a solved-but-wrong answer: do not warm-start from it
            torques, _ = saturate(min_norm_torques(jac, wrench), ff, self.limits)
            return self._result(
                torques, ff, jac, wrench, fail[0], iterations, start, detail=fail[1]
            )
        torques = np.empty(N_JOINTS)
        _core.clip_torques(x, ff, self.limits, torques)  # solver tolerance at the bounds
        return self._result(torques, ff, jac, wrench, OPTIMAL, iterations, start, violation)

    def _run_solver(
        self,
    ) -> tuple[NDArray[np.float64] | None, tuple[AllocationStatus, str] | None, int]:
        """The QP's answer x (or None), a failure (status, detail) or None, and the
        solver's iterations; the statuses and details of DaqpBackend and Allocator."""
        if self._daqp is None:
            assert self.backend is not None  # the qp mode has one
            solution = self.backend.solve(self._problem(), self.torque_prev.copy())
            if solution.status != "optimal":
                reason = (
                    FALLBACK_INFEASIBLE
                    if solution.status == "infeasible"
                    else FALLBACK_SOLVER_ERROR
                )
                return None, (reason, solution.detail), solution.iterations
            return solution.x, None, solution.iterations
        try:
            x, _, exitflag, info = self._daqp(
                self._H,
                self._f,
                self._A,
                self._upper,
                self._lower,
                self._sense,
                **self.config.solver_settings,
            )
        except Exception as exc:
            return None, (FALLBACK_SOLVER_ERROR, f"daqp: {exc}"), -1
        iterations = int(info.get("iterations", -1))
        if exitflag == 1:
            return np.asarray(x, dtype=float), None, iterations
        reason = FALLBACK_INFEASIBLE if exitflag == -1 else FALLBACK_SOLVER_ERROR
        return None, (reason, f"daqp exitflag {exitflag}"), iterations

    def _problem(self) -> QpProblem:
        """The built QP as a :class:`QpProblem` (copies: the arrays are refilled)."""
        n, rows, eq = N_JOINTS, self.qp.inequalities, self.qp.equalities
        A, upper = self._A, self._upper
        return QpProblem(
            self._H.copy(),
            self._f.copy(),
            A[:rows].copy(),
            upper[n : n + rows].copy(),
            A[rows : rows + eq].copy(),
            upper[n + rows : n + rows + eq].copy(),
            self._lower[:n].copy(),
            upper[:n].copy(),
        )

    def _result(
        self,
        torques: NDArray[np.float64],
        ff: NDArray[np.float64],
        jac: NDArray[np.float64],
        wrench: NDArray[np.float64],
        status: AllocationStatus,
        iterations: int,
        start: float,
        violation: float = 0.0,
        detail: str = "",
    ) -> Allocation:
        residual = _core.settle(jac, torques, ff, wrench, self.limits, self.torque_prev)
        if not math.isfinite(residual):  # a feedforward near the largest float: numpy's guard
            residual = delivered_residual(jac, torques, ff, wrench)
        return Allocation(
            torques,
            self.mode,
            self.solver,
            status,
            iterations,
            time.perf_counter() - start,
            residual,
            violation,
            detail,
        )


class CompiledPeriod:
    """What a compiled :class:`~allocator.control.controller.Controller` runs: the
    estimator, the law and the allocator of the current mode on the kernels.

    Args:
        vehicle: the vehicle description.
        estimator: estimator settings (None: defaults).
        friction_compensation: add ``M_f(qdot)`` to the torques as a feedforward.
        pose: initial pose (x, y, psi) in W.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        estimator: EstimatorConfig | None = None,
        friction_compensation: bool = True,
        pose: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        self.vehicle = vehicle
        self.friction_compensation = friction_compensation
        self.estimator = CompiledEstimator(vehicle, estimator, pose)
        self._check = _core.FrameCheck(MAX_JOINT_RATE, MIN_PERIOD, MAX_PERIOD)
        self._info = np.empty(3)
        self._no_slip = np.zeros(N_JOINTS)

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
        self._law = _core.Law(self.vehicle, gains or Gains(), self.friction_compensation)
        self.allocator, self.mode = new_allocator, mode
        self._naive, self._uses_slip = mode == NAIVE, mode in (PINV, QP)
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
        if not self._check.ok(q, qdot, dt, reference):
            q, qdot, dt, reference = checked_frame(q, qdot, dt, reference)
        empty = np.empty
        twist, twist_naive, pose = empty(3), empty(3), empty(3)
        slip, predicted, jacobian = empty(N_JOINTS), empty(N_JOINTS), empty((N_JOINTS, 3))
        subset = empty(N_JOINTS, dtype=bool)
        info = self._info
        self.estimator.core.estimate(
            q, qdot, dt, True, twist, twist_naive, pose, slip, subset, predicted, jacobian, info
        )
        variance, noise_variance, consensus = info.tolist()
        estimate = Estimate(
            twist,
            twist_naive,
            pose,
            slip,
            subset,
            variance,
            noise_variance,
            consensus != 0.0,
            predicted,
            jacobian,
        )
        _core.integrate_pose(naive_pose, twist_naive, dt)  # every period: modes may switch
        if self._naive:
            twist, pose = twist_naive, naive_pose.copy()
        wrench, feedforward, acceleration, pose_error = (
            empty(3),
            empty(N_JOINTS),
            empty(3),
            empty(3),
        )
        reference_pose, velocity, reference_acceleration = reference
        self._law.compute_at(
            reference_pose,
            velocity,
            reference_acceleration,
            pose,
            twist,
            q,
            qdot,
            wrench,
            feedforward,
            acceleration,
            pose_error,
        )
        control = ControlOutput(wrench, feedforward, acceleration, pose_error)
        allocation = self.allocator.allocate(
            wrench, slip if self._uses_slip else self._no_slip, jacobian, feedforward
        )
        return PeriodOutput(allocation.torques, pose, twist, estimate, control, allocation)
