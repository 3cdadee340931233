"""The allocator: one interface over the allocation modes, selected by name.

* ``pinv``: the paper's law, ``tau = (C^T)^+ F + N K_1 S`` (eq. 19, 24, 25), with the
  null-space step limited so it never reverses a slipping joint's torque, scaled
  down uniformly if it exceeds a motor limit (status "saturated").
* ``qp``: the slip-weighted QP with friction pyramids and motor limits
  (:mod:`allocator.allocation.problem`), solved by a named backend. When the QP is
  infeasible, the solver fails, its answer is not finite or violates the
  constraints, or the solve overruns the time budget, the saturated pseudo-inverse
  is returned instead with status ``fallback_<reason>`` (:class:`AllocationStatus`).

Either way the torques are finite and within the motor limits.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.allocation.backends import QpBackend, SolveStatus, make_backend
from allocator.allocation.pinv import limit_null_step, min_norm_torques, null_space_term, saturate
from allocator.allocation.problem import AllocationQp, QpProblem, QpWeights
from allocator.allocation.result import Allocation, AllocationMode, AllocationStatus
from allocator.errors import InputError, UnknownModeError, shown
from allocator.model.kinematics import N_JOINTS, ROLL, STEER
from allocator.model.vehicle import Vehicle
from allocator.validation import as_nonnegative, as_number, as_vector, check_at_most

MODES = tuple(AllocationMode)  #: the allocation modes (:class:`AllocationMode` members)
MAX_MU = 10.0  #: [-] largest friction coefficient accepted (rubber on dry concrete is ~1)


def delivered_residual(
    jac: NDArray[np.float64],
    torques: NDArray[np.float64],
    feedforward: NDArray[np.float64],
    wrench: NDArray[np.float64],
) -> float:
    """``||C^T (tau - tau_ff) - F||`` [N, N m mixed]: how far the allocated torques are
    from delivering the wrench; finite even when a feedforward near the largest float
    overflows the square (then the largest float at most)."""
    error = jac.T @ (torques - feedforward) - wrench
    residual = math.sqrt(error @ error)
    if not math.isfinite(residual):
        residual = min(math.hypot(*np.nan_to_num(error).tolist()), sys.float_info.max)
    return residual


#: [N m per unit slip] largest null-space gain: the slip ratio is clipped to 10 by the
#: estimator, so this already asks far beyond any motor's limit
MAX_NULL_SPACE_GAIN = 1e3


@dataclass(frozen=True)
class AllocatorConfig:
    """Options of :class:`Allocator` beyond mode and solver.

    Attributes:
        null_space_gain: (k_roll, k_steer) of ``K_1 = -diag(k)`` in the pinv mode
            and in the qp mode's null-space reference (``null_space_reference``)
            [N m per unit slip], each in [0, :data:`MAX_NULL_SPACE_GAIN`]; (0, 0) is
            the plain pseudo-inverse.
        weights: QP weights and constraint options.
        mu: nominal friction coefficient for the cones, in (0, :data:`MAX_MU`]; None ->
            the vehicle's.
        time_budget: QP solve-time budget [s], at most 1; None disables the overrun
            check (deterministic experiments).
        violation_tolerance: constraint violation accepted from a solver [N, N m],
            at most 1.
        solver_settings: passed to the backend (e.g. ``{"eps_abs": 1e-8}`` for osqp).
    """

    null_space_gain: tuple = (1.0, 0.1)
    weights: QpWeights = field(default_factory=QpWeights)
    mu: float | None = None
    time_budget: float | None = None
    violation_tolerance: float = 1e-4
    solver_settings: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        gains = as_vector("null_space_gain", self.null_space_gain, 2)
        if np.any(gains < 0):
            raise InputError("null_space_gain", f"must be >= 0. Got: {gains.tolist()}")
        if np.any(gains > MAX_NULL_SPACE_GAIN):
            raise InputError(
                "null_space_gain", f"must be <= {MAX_NULL_SPACE_GAIN:g}. Got: {gains.tolist()}"
            )
        if not isinstance(self.weights, QpWeights):
            raise InputError("weights", f"must be a QpWeights. Got: {shown(self.weights)}")
        if self.mu is not None:
            as_number("mu", self.mu, low=0.0, strict_low=True, high=MAX_MU)
        if self.time_budget is not None:
            check_at_most("time_budget", as_nonnegative("time_budget", self.time_budget), 1.0, " s")
        check_at_most(
            "violation_tolerance",
            as_nonnegative("violation_tolerance", self.violation_tolerance),
            1.0,
        )
        if not isinstance(self.solver_settings, Mapping) or not all(
            isinstance(key, str) for key in self.solver_settings
        ):
            raise InputError(
                "solver_settings",
                f"must be a table of setting names to values. Got: {shown(self.solver_settings)}",
            )


#: [N, N m] wrenches beyond this (max-norm) are scaled down to it, direction kept:
#: far above anything 8 motors can deliver, and every mode saturates them anyway.
WRENCH_CAP = 1e9
#: [-] slip ratios beyond this are clipped to it (the estimator's own clip is 10).
SLIP_CAP = 1e6


def _sanitize(
    wrench: NDArray[np.float64], slip: NDArray[np.float64], feedforward: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], str]:
    """Bound the unchecked inputs of :meth:`Allocator._allocate`: returns the wrench
    (scaled to :data:`WRENCH_CAP` if larger), the slip (NaN -> 0, clipped to
    :data:`SLIP_CAP`), the feedforward (NaN -> 0; +-inf are clipped to the limits
    later) and a reason if the wrench is not finite ("" otherwise). In-range inputs
    are returned unchanged: one dot product each."""
    problem = ""
    if not wrench @ wrench <= WRENCH_CAP * WRENCH_CAP:  # also NaN and overflow
        peak = float(np.abs(wrench).max())
        if math.isfinite(peak):
            wrench = wrench * (WRENCH_CAP / peak)
        else:
            problem = f"non-finite wrench {wrench.tolist()}: no torque allocated"
            wrench = np.zeros(3)
    if not slip @ slip <= SLIP_CAP * SLIP_CAP:
        slip = np.clip(np.nan_to_num(slip, nan=0.0), -SLIP_CAP, SLIP_CAP)
    if not math.isfinite(feedforward @ feedforward) and not np.isfinite(feedforward).all():
        feedforward = np.nan_to_num(feedforward, nan=0.0)
    return wrench, slip, feedforward, problem


class Allocator:
    """Distributes a body wrench over the 8 motors.

    Args:
        vehicle: the vehicle description.
        mode: an :class:`AllocationMode` or its name, "pinv" or "qp".
        solver: QP backend name for the qp mode ("daqp", "osqp", or a qpsolvers name).
        config: further options (:class:`AllocatorConfig`).

    Raises:
        UnknownModeError, UnknownSolverError: naming the bad value and the choices.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        mode: AllocationMode | str = AllocationMode.QP,
        solver: str = "daqp",
        config: AllocatorConfig | None = None,
    ):
        if not isinstance(mode, str) or mode not in MODES:
            raise UnknownModeError(
                f"mode: unknown allocation mode {shown(mode)}; choose one of {', '.join(MODES)}"
            )
        self.vehicle = vehicle
        self.mode = mode = AllocationMode(mode)
        self.config = config or AllocatorConfig()
        self.limits = vehicle.torque_max
        self._gain = np.empty(N_JOINTS)
        self._gain[ROLL], self._gain[STEER] = self.config.null_space_gain
        self._null_space = bool(self._gain.any())
        uses_qp = mode is AllocationMode.QP
        self.qp = (
            AllocationQp(vehicle, self.config.weights, self.config.mu, self.config.null_space_gain)
            if uses_qp
            else None
        )
        self.backend = make_backend(solver, **self.config.solver_settings) if uses_qp else None
        self.solver = solver if uses_qp else "numpy"
        self._no_feedforward = np.zeros(N_JOINTS)
        self._minus_limits = -self.limits
        self._prev_bound = (2.0 * float(self.limits.min())) ** 2
        self.reset()

    def reset(self) -> None:
        """Forget the previous torques (smoothing term, warm start) and remembered slip."""
        self.torque_prev = np.zeros(N_JOINTS)  # allocated part, without feedforward
        if self.qp is not None:
            self.qp.reset()

    def allocate(
        self,
        wrench: ArrayLike,
        steer: ArrayLike,
        slip: ArrayLike | None = None,
        normal_load: ArrayLike | None = None,
        feedforward: ArrayLike | None = None,
    ) -> Allocation:
        """Motor torques for one period: ``tau = tau_alloc + feedforward`` with
        ``C^T tau_alloc = F`` (as nearly as the mode's constraints allow).

        Args:
            wrench: (3,) desired body wrench F [N, N, N m].
            steer: (4,) steering angles phi_i [rad].
            slip: (8,) joint slip ratios [-] (zeros if None).
            normal_load: (4,) wheel normal loads [N] (static share if None).
            feedforward: (8,) joint torques [N m] added to the allocated ones, e.g.
                drive-train friction compensation (zeros if None). The motor limits
                apply to the sum.
        """
        wrench_ = as_vector("wrench", wrench, 3)
        steer_ = as_vector("steer", steer, 4)
        slip_ = np.zeros(N_JOINTS) if slip is None else as_vector("slip", slip, N_JOINTS)
        if normal_load is None:
            load = self.vehicle.normal_load_static
        else:
            load = as_vector("normal_load", normal_load, 4)
            if np.any(load < 0):
                raise InputError("normal_load", f"must be >= 0. Got: {load.tolist()}")
        if feedforward is None:
            feedforward_ = self._no_feedforward
        else:
            feedforward_ = as_vector("feedforward", feedforward, N_JOINTS)
        return self._allocate(wrench_, steer_, slip_, load, None, feedforward_)

    def _allocate(
        self,
        wrench: NDArray[np.float64],
        steer: NDArray[np.float64],
        slip: NDArray[np.float64],
        normal_load: NDArray[np.float64],
        jac: NDArray[np.float64] | None = None,
        feedforward: NDArray[np.float64] | None = None,
    ) -> Allocation:
        """:meth:`allocate` without input checks; ``jac`` is C at ``steer`` if known.

        The arguments come from the control law and the estimator unchecked; values
        that only absurd inputs produce are made harmless first (:func:`_sanitize`),
        so the torques are finite and within the limits whatever arrives.
        """
        start = time.perf_counter()
        if jac is None:
            jac = self.vehicle.kinematics.jacobian(steer)
        if feedforward is None:
            feedforward = self._no_feedforward
        wrench, slip, feedforward, problem = _sanitize(wrench, slip, feedforward)
        if problem:  # a non-finite wrench: nothing to allocate, the feedforward alone
            torques, _ = saturate(np.zeros(N_JOINTS), feedforward, self.limits)
            status = (
                AllocationStatus.SATURATED
                if self.mode is AllocationMode.PINV
                else AllocationStatus.FALLBACK_SOLVER_ERROR
            )
            result = self._result(
                torques, feedforward, jac, np.zeros(3), status, 0, start, detail=problem
            )
            self._remember(result.torques - feedforward)
            return result
        if self.mode is AllocationMode.PINV:
            base = min_norm_torques(jac, wrench)
            if self._null_space:
                base = base + limit_null_step(base, null_space_term(jac, slip, self._gain), slip)
            torques, scaled = saturate(base, feedforward, self.limits)
            status = AllocationStatus.SATURATED if scaled else AllocationStatus.OK
            result = self._result(torques, feedforward, jac, wrench, status, 0, start)
        else:
            assert self.qp is not None and self.backend is not None  # the qp mode has both
            qp = self.qp.build(jac, wrench, slip, normal_load, self.torque_prev, feedforward)
            result = self._solve(self.backend, qp, jac, wrench, feedforward, start)
        self._remember(result.torques - feedforward)
        return result

    def _remember(self, allocated: NDArray[np.float64]) -> None:
        """Keep the allocated torques for the smoothing term and the warm start, within
        +-2 limits (a no-op unless the feedforward alone exceeded a limit: then the
        difference is not a torque any motor applied)."""
        if not allocated @ allocated <= self._prev_bound:
            allocated = np.clip(allocated, -2.0 * self.limits, 2.0 * self.limits)
        self.torque_prev = allocated

    def _solve(
        self,
        backend: QpBackend,
        problem: QpProblem,
        jac: NDArray[np.float64],
        wrench: NDArray[np.float64],
        feedforward: NDArray[np.float64],
        start: float,
    ) -> Allocation:
        solution = backend.solve(problem, self.torque_prev)
        x = solution.x
        fail = None
        if solution.status != SolveStatus.OPTIMAL:
            infeasible = solution.status == SolveStatus.INFEASIBLE
            fail = (
                AllocationStatus.FALLBACK_INFEASIBLE
                if infeasible
                else AllocationStatus.FALLBACK_SOLVER_ERROR,
                solution.detail,
            )
        elif x is None or x.shape != (N_JOINTS,) or not math.isfinite(x @ x):
            fail = (AllocationStatus.FALLBACK_SOLVER_ERROR, "non-finite solution")
        else:
            violation = problem.violation(x)
            budget = self.config.time_budget
            if violation > self.config.violation_tolerance:
                fail = (
                    AllocationStatus.FALLBACK_SOLVER_ERROR,
                    f"constraint violation {violation:.3g}",
                )
            elif budget is not None and time.perf_counter() - start > budget:
                fail = (AllocationStatus.FALLBACK_OVERRUN, f"solve exceeded {budget * 1e6:.0f} us")
        if fail is not None:
            status, detail = fail
            if status is not AllocationStatus.FALLBACK_OVERRUN and hasattr(backend, "discard"):
                backend.discard()  # a solved-but-wrong answer: do not warm-start from it
            torques, _ = saturate(min_norm_torques(jac, wrench), feedforward, self.limits)
            return self._result(
                torques, feedforward, jac, wrench, status, solution.iterations, start, detail=detail
            )
        assert x is not None  # no failure: an optimal solution
        # clip: solver tolerance at the bounds
        torques = np.minimum(np.maximum(x + feedforward, self._minus_limits), self.limits)
        return self._result(
            torques,
            feedforward,
            jac,
            wrench,
            AllocationStatus.OPTIMAL,
            solution.iterations,
            start,
            violation,
        )

    def _result(
        self,
        torques: NDArray[np.float64],
        feedforward: NDArray[np.float64],
        jac: NDArray[np.float64],
        wrench: NDArray[np.float64],
        status: AllocationStatus,
        iterations: int,
        start: float,
        violation: float = 0.0,
        detail: str = "",
    ) -> Allocation:
        return Allocation(
            torques,
            self.mode,
            self.solver,
            status,
            iterations,
            time.perf_counter() - start,
            delivered_residual(jac, torques, feedforward, wrench),
            violation,
            detail,
        )
