"""The record of one closed-loop run: the one time-series type of every source.

Built by :func:`sim.experiment.run_mode` (in process), :func:`sim.plant_node.record_lockstep`
(over Zenoh), :func:`allocator.recording.reader.record_of_recording` (a recording) and
the replays (:mod:`allocator.recording.replay`); read by the metrics
(:mod:`allocator.evaluation.metrics`) and the figures (:mod:`allocator.plot.figures`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from allocator.evaluation.metrics import (
    error_statistics,
    fallback_count,
    mean_abs_slip,
    slip_excited_fraction,
    solve_time_percentiles_us,
    torque_rms,
    tracking_error,
    wheel_metrics,
)


@dataclass
class RunRecord:
    """Time series of one run, one row per control period (truth after the step).

    Attributes:
        mode: controller mode.
        time: (N,) [s].
        desired: (N, 3) desired poses (x, y, psi) in W [m, m, rad].
        estimated: (N, 3) the pose fed back (the estimator's) in W.
        slip: (N, 8) estimated slip ratios [-], joint order.
        torques: (N, 8) commands [N m], joint order (NaN rows: no command known).
        solve_time: (N,) allocation time [s].
        subset: (N, 8) joints used by the estimator.
        statuses: allocation status -> count.
        wall: wall time of the run [s]; None when unknown (a recording).
        actual: (N, 3) true poses in W; None without truth (a real vehicle, a replay).
        contact_slip: (N, 4) true contact slip speed per wheel [m/s]; None without truth.
        step_time: (N,) wall time of each period's loop body [s] (in-process runs only).
        error: (N,) E(t) of eq. (26) [m], from ``desired`` and ``actual``
            (:func:`~allocator.evaluation.metrics.tracking_error`); None without truth.
    """

    mode: str
    time: NDArray[np.float64]
    desired: NDArray[np.float64]
    estimated: NDArray[np.float64]
    slip: NDArray[np.float64]
    torques: NDArray[np.float64]
    solve_time: NDArray[np.float64]
    subset: NDArray[np.bool_]
    statuses: dict
    wall: float | None = None
    actual: NDArray[np.float64] | None = None
    contact_slip: NDArray[np.float64] | None = None
    step_time: NDArray[np.float64] | None = None
    error: NDArray[np.float64] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        if self.actual is not None:
            self.error = tracking_error(self.desired, self.actual)

    @property
    def frames(self) -> int:
        """Rows of the record."""
        return len(self.time)

    @property
    def has_truth(self) -> bool:
        """The record carries the true poses (and so E(t))."""
        return self.actual is not None

    def metrics(self) -> dict:
        """The per-mode entry of ``pcv compare --json`` (docs/experiments.md).

        A record without truth (a real vehicle's recording) has None for the E and
        contact-slip entries; one without a wall time has None for ``wall_s``.
        ``wheels`` holds each wheel's entries (:func:`~allocator.evaluation.metrics.wheel_metrics`),
        ``slip_excited_fraction`` the fraction of periods with some wheel slipping
        (:func:`~allocator.evaluation.metrics.slip_excited_fraction`, None without truth);
        the keys before ``wheels`` are the per-joint and per-run ones of the first schema.
        """
        error = self.error
        p50, p99 = solve_time_percentiles_us(self.solve_time)
        statistics = (
            error_statistics(error)
            if error is not None
            else dict.fromkeys(("mean_error_m", "rms_error_m", "max_error_m", "final_error_m"))
        )
        return {
            **statistics,
            "mean_abs_slip": mean_abs_slip(self.slip),
            "torque_rms_nm": torque_rms(self.torques).tolist(),
            "solve_us_p50": p50,
            "solve_us_p99": p99,
            "fallbacks": fallback_count(self.statuses),
            "wall_s": None if self.wall is None else float(self.wall),
            "mean_contact_slip_mps": (
                None if self.contact_slip is None else self.contact_slip.mean(axis=0).tolist()
            ),
            "statuses": dict(self.statuses),
            "wheels": wheel_metrics(self.slip, self.torques, self.subset, self.contact_slip),
            "slip_excited_fraction": (
                None if self.contact_slip is None else slip_excited_fraction(self.contact_slip)
            ),
        }


def record_of_states(
    mode: str,
    time: NDArray[np.float64],
    states: Sequence,
    torques: NDArray[np.float64],
    *,
    desired: NDArray[np.float64] | None = None,
    actual: NDArray[np.float64] | None = None,
    contact_slip: NDArray[np.float64] | None = None,
    statuses: dict | None = None,
    wall: float | None = None,
) -> RunRecord:
    """A record whose estimator and allocation series come from allocator states.

    Args:
        states: one per row, with the fields of :class:`allocator.wire.values.AllocatorState`
            (``pose``, ``pose_error``, ``slip``, ``subset``, ``solve_time``, ``status``), or
            None where a state is missing (NaN rows, no subset, no status counted).
        torques: (N, 8) the commands of the rows [N m].
        desired: (N, 3) desired poses; default: each state's estimated pose plus its
            pose error (both in W).
        statuses: status -> count; default: counted over the states.
    """
    nan3, nan8 = np.full(3, np.nan), np.full(8, np.nan)
    estimated = np.array([nan3 if s is None else s.pose for s in states]).reshape(-1, 3)
    if desired is None:
        desired = np.array(
            [nan3 if s is None else np.asarray(s.pose) + np.asarray(s.pose_error) for s in states]
        ).reshape(-1, 3)
    if statuses is None:
        statuses = dict(Counter(s.status for s in states if s is not None))
    return RunRecord(
        mode,
        np.asarray(time),
        desired,
        estimated,
        np.array([nan8 if s is None else s.slip for s in states]).reshape(-1, 8),
        np.asarray(torques),
        np.array([np.nan if s is None else s.solve_time for s in states], dtype=float),
        np.array(
            [np.zeros(8, bool) if s is None else s.subset for s in states], dtype=bool
        ).reshape(-1, 8),
        statuses,
        wall,
        actual,
        contact_slip,
    )
