"""The value every allocation mode returns."""

from __future__ import annotations

from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray


class AllocationMode(StrEnum):
    """How the :class:`~allocator.allocation.allocator.Allocator` distributes the wrench."""

    PINV = "pinv"  #: pseudo-inverse with the slip-driven null-space term
    QP = "qp"  #: the slip-weighted QP, the saturated pseudo-inverse as its fallback


class AllocationStatus(StrEnum):
    """How the torques of an :class:`Allocation` were obtained (``pcv.v1.AllocationStatus``
    on the wire; the value is the string of recordings and JSON). ``FALLBACK_*``: the QP
    was not used and the saturated pseudo-inverse was returned instead."""

    OPTIMAL = "optimal"  #: QP solved
    OK = "ok"  #: pseudo-inverse within the motor limits
    SATURATED = "saturated"  #: pseudo-inverse scaled down to the limits
    FALLBACK_INFEASIBLE = "fallback_infeasible"  #: QP infeasible
    FALLBACK_SOLVER_ERROR = "fallback_solver_error"  #: QP solver failed or answered wrong
    FALLBACK_OVERRUN = "fallback_overrun"  #: QP over its time budget

    @property
    def is_fallback(self) -> bool:
        """True if the saturated pseudo-inverse replaced the QP's answer."""
        return self in _FALLBACKS


_FALLBACKS = frozenset(
    {
        AllocationStatus.FALLBACK_INFEASIBLE,
        AllocationStatus.FALLBACK_SOLVER_ERROR,
        AllocationStatus.FALLBACK_OVERRUN,
    }
)

#: Statuses of an :class:`Allocation`, as a tuple (:class:`AllocationStatus` members).
STATUSES = tuple(AllocationStatus)


class Allocation(NamedTuple):
    """Motor torques for one period, with telemetry.

    Attributes:
        torques: (8,) motor torques [N m], joint order, always finite and within limits.
        mode: the :class:`AllocationMode`.
        backend: QP backend name, or "numpy" for the pseudo-inverse.
        status: an :class:`AllocationStatus`: optimal (QP solved), ok (pinv within
            limits), saturated (pinv scaled down to the motor limits), or
            fallback_<reason>.
        iterations: solver iterations (0 for pinv, -1 if the backend does not say).
        solve_time: wall time of the allocation [s], building and solving.
        residual: delivered-force error ``||C^T (tau - tau_ff) - F||`` [N, N m mixed
            2-norm], tau_ff the feedforward torques.
        violation: worst violation of the friction pyramids and torque limits by the
            solver's answer before the final clip [N or N m]; 0 when all hold.
        detail: a human-readable reason for fallbacks (empty otherwise).
    """

    torques: NDArray[np.float64]
    mode: AllocationMode
    backend: str
    status: AllocationStatus
    iterations: int
    solve_time: float
    residual: float
    violation: float
    detail: str = ""

    @property
    def fallback(self) -> bool:
        """True if the saturated pseudo-inverse replaced the QP's answer."""
        return AllocationStatus(self.status).is_fallback
