"""The value every allocation mode returns."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Statuses of an :class:`Allocation`. ``fallback_*`` mean the QP was not used and
#: the saturated pseudo-inverse was returned instead.
STATUSES = ("optimal", "ok", "saturated", "fallback_infeasible", "fallback_solver_error",
            "fallback_overrun")


class Allocation(NamedTuple):
    """Motor torques for one period, with telemetry.

    Attributes:
        torques: (8,) motor torques [N m], joint order, always finite and within limits.
        mode: "pinv" or "qp".
        backend: QP backend name, or "numpy" for the pseudo-inverse.
        status: one of :data:`STATUSES`: "optimal" (QP solved), "ok" (pinv within
            limits), "saturated" (pinv scaled down to the motor limits), or
            "fallback_<reason>".
        iterations: solver iterations (0 for pinv, -1 if the backend does not say).
        solve_time: wall time of the allocation [s], building and solving.
        residual: delivered-force error ``||C^T (tau - tau_ff) - F||`` [N, N m mixed
            2-norm], tau_ff the feedforward torques.
        violation: worst violation of the friction pyramids and torque limits by the
            solver's answer before the final clip [N or N m]; 0 when all hold.
        detail: a human-readable reason for fallbacks (empty otherwise).
    """

    torques: np.ndarray
    mode: str
    backend: str
    status: str
    iterations: int
    solve_time: float
    residual: float
    violation: float
    detail: str = ""

    @property
    def fallback(self) -> bool:
        """True if the saturated pseudo-inverse replaced the QP's answer."""
        return self.status.startswith("fallback")
