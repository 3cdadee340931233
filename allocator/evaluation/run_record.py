"""The record of one closed-loop run and its metrics (the ``--json`` schema of
docs/experiments.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from allocator.allocation.result import AllocationStatus


@dataclass
class RunRecord:
    """Time series of one run, one row per control period (truth after the step).

    Attributes:
        mode: controller mode.
        time: (N,) [s]; desired: (N, 3) and actual: (N, 3) poses in W; estimated:
        (N, 3) the pose fed back; error: (N,) E(t) of eq. (26) [m]; slip: (N, 8)
        estimated slip ratios; contact_slip: (N, 4) true contact slip speed [m/s];
        torques: (N, 8) commands [N m]; solve_time: (N,) allocation time [s];
        subset: (N, 8) joints used by the estimator; statuses: count per status;
        wall: wall time of the run [s].
    """

    mode: str
    time: np.ndarray
    desired: np.ndarray
    actual: np.ndarray
    estimated: np.ndarray
    error: np.ndarray
    slip: np.ndarray
    contact_slip: np.ndarray
    torques: np.ndarray
    solve_time: np.ndarray
    subset: np.ndarray
    statuses: dict
    wall: float
    step_time: np.ndarray | None = None  # (N,) wall time of each period's loop body [s]

    def metrics(self) -> dict:
        """The per-mode entry of ``--json`` (docs/experiments.md)."""
        fallbacks = sum(n for s, n in self.statuses.items() if AllocationStatus(s).is_fallback)
        return {
            "mean_error_m": float(self.error.mean()),
            "rms_error_m": float(math.sqrt((self.error**2).mean())),
            "max_error_m": float(self.error.max()),
            "final_error_m": float(self.error[-1]),
            "mean_abs_slip": np.abs(self.slip).mean(axis=0).tolist(),
            "torque_rms_nm": np.sqrt((self.torques**2).mean(axis=0)).tolist(),
            "solve_us_p50": float(np.percentile(self.solve_time, 50) * 1e6),
            "solve_us_p99": float(np.percentile(self.solve_time, 99) * 1e6),
            "fallbacks": int(fallbacks),
            "wall_s": float(self.wall),
            "mean_contact_slip_mps": self.contact_slip.mean(axis=0).tolist(),
            "statuses": dict(self.statuses),
        }
