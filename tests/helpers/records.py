"""Synthetic run records (:class:`~allocator.evaluation.run_record.RunRecord`) for the
metrics, table and figure tests: a sine path, a chosen wheel slipping in a burst."""

import numpy as np

from allocator.evaluation.run_record import RunRecord


def slipping_record(
    mode: str = "qp",
    wheel: int = 3,
    frames: int = 2000,
    error: float = 1e-3,
    slip_peak: float = 12.0,
    period: float = 1e-3,
) -> RunRecord:
    """A record of ``frames`` periods on a sine path whose wheel ``wheel`` (1-4) slips
    between 40 % and 60 % of the run (estimated roll slip up to ``slip_peak``, clipped
    at 10 as the estimator does; true contact slip 0.2 m/s); the other wheels grip.
    The true pose is off the desired one by ``error`` [m] across the path."""
    time = period * np.arange(1, frames + 1)
    x = 0.2 * time
    desired = np.column_stack([x, 0.5 * np.sin(x), np.zeros(frames)])
    actual = desired + np.column_stack([np.zeros(frames), np.full(frames, error), np.zeros(frames)])
    estimated = desired.copy()
    burst = (time > 0.4 * time[-1]) & (time < 0.6 * time[-1])
    slip = np.full((frames, 8), 1e-3)
    slip[burst, 2 * (wheel - 1)] = np.clip(
        slip_peak * np.sin(np.linspace(0, np.pi, burst.sum())), -10, 10
    )
    slip[burst, 2 * (wheel - 1) + 1] = -0.5
    contact = np.full((frames, 4), 1e-5)
    contact[burst, wheel - 1] = 0.2
    subset = np.ones((frames, 8), bool)
    subset[burst, 2 * (wheel - 1) : 2 * wheel] = False
    torques = np.ones((frames, 8))
    torques[:, 2 * (wheel - 1)] = 3.0
    return RunRecord(
        mode,
        time,
        desired,
        estimated,
        slip,
        torques,
        np.full(frames, 2e-5),
        subset,
        {"optimal": frames},
        wall=1.0,
        actual=actual,
        contact_slip=contact,
    )
