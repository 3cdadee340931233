"""Metrics of a run: the tracking error E(t) (eq. 26) and its statistics, slip
statistics (per joint and per wheel), torque RMS, solve-time percentiles and fallback
counts.

One implementation for every source of a :class:`~allocator.evaluation.run_record.RunRecord`
(an in-process run, a Zenoh run, a recording, a replay) and for the figures.
:meth:`~allocator.evaluation.run_record.RunRecord.metrics` is the per-mode entry of
``pcv compare --json`` (docs/experiments.md); its keys and values are part of that contract.

.. math::

    E(t) = \\sqrt{(x_d(t) - x(t))^2 + (y_d(t) - y(t))^2}

with the desired pose :math:`(x_d, y_d)` and the true pose :math:`(x, y)`, both in W.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from allocator.allocation.result import AllocationStatus
from allocator.model.kinematics import N_CASTERS

#: true contact slip speed above which a wheel counts as slipping in a period [m/s]
SLIPPING_CONTACT_SPEED = 0.01


def tracking_error(
    desired: NDArray[np.float64], actual: NDArray[np.float64]
) -> NDArray[np.float64]:
    """E(t) of eq. (26): the distance from the desired to the actual position [m].

    Args:
        desired: (N, 3) or (N, 2) desired poses (x, y, ...) in W [m], or one (3,) or (2,).
        actual: the true poses in W [m], row for row.

    Returns:
        (N,) E per row [m], or a scalar for one pose.
    """
    desired, actual = np.asarray(desired), np.asarray(actual)
    return np.hypot(*(desired[..., :2] - actual[..., :2]).T)


def contact_slip_speed(contact_slip: NDArray[np.float64]) -> NDArray[np.float64]:
    """Speed of the true contact slip per wheel [m/s]: ``(..., 4, 2)`` longitudinal
    and lateral components in each contact frame -> ``(..., 4)``."""
    contact_slip = np.asarray(contact_slip)
    return np.hypot(contact_slip[..., 0], contact_slip[..., 1])


def slip_excited_fraction(contact_slip: NDArray[np.float64]) -> float:
    """The fraction of periods [-] in which some wheel's true contact slip speed exceeds
    :data:`SLIPPING_CONTACT_SPEED`: how much of a run excites slip at all (a scenario
    that does not, tests nothing; docs/experiments.md, "The scenario suite").

    Args:
        contact_slip: (N, 4) true contact slip speed per wheel [m/s], N >= 1.
    """
    return float((np.asarray(contact_slip) > SLIPPING_CONTACT_SPEED).any(axis=1).mean())


def error_statistics(error: NDArray[np.float64]) -> dict[str, float]:
    """Mean, RMS, maximum and final E [m] of an (N,) tracking error, N >= 1."""
    return {
        "mean_error_m": float(error.mean()),
        "rms_error_m": float(math.sqrt((error**2).mean())),
        "max_error_m": float(error.max()),
        "final_error_m": float(error[-1]),
    }


def mean_abs_slip(slip: NDArray[np.float64]) -> list[float]:
    """(8,) mean |slip ratio| per joint [-] of (N, 8) estimated slip ratios."""
    return np.abs(slip).mean(axis=0).tolist()


def torque_rms(torques: NDArray[np.float64]) -> NDArray[np.float64]:
    """(8,) RMS torque per joint [N m] of (N, 8) commands."""
    return np.sqrt((torques**2).mean(axis=0))


def solve_time_percentiles_us(solve_time: NDArray[np.float64]) -> tuple[float, float]:
    """The 50th and 99th percentiles [us] of (N,) allocation times [s], N >= 1."""
    return (float(np.percentile(solve_time, 50) * 1e6), float(np.percentile(solve_time, 99) * 1e6))


def fallback_count(statuses: Mapping[str, int]) -> int:
    """How many periods fell back (status -> count; ``fallback_*`` statuses)."""
    return int(sum(n for status, n in statuses.items() if AllocationStatus(status).is_fallback))


def wheel_metrics(
    slip: NDArray[np.float64],
    torques: NDArray[np.float64],
    subset: NDArray[np.bool_],
    contact_slip: NDArray[np.float64] | None = None,
) -> dict[str, dict[str, float | None]]:
    """The per-wheel entries of a run: wheel ``"1"`` .. ``"4"`` -> its metrics.

    Wheel i has the joints roll_i and steer_i (joint indices 2i - 2 and 2i - 1). For each:

    * ``mean_abs_slip_roll``, ``mean_abs_slip_steer`` [-]: the estimated slip ratio's
      mean |s|, the same numbers as :func:`mean_abs_slip` at those joints;
    * ``max_abs_slip_roll``, ``max_abs_slip_steer`` [-]: its largest |s| (at most the
      estimator's clip, ``EstimatorConfig.slip_max``);
    * ``left_out_roll``, ``left_out_steer`` [-]: the fraction of periods in which the
      joint was not in the estimator's subset (eq. 18);
    * ``torque_rms_nm_roll``, ``torque_rms_nm_steer`` [N m]: as :func:`torque_rms`;
    * ``mean_contact_slip_mps``, ``max_contact_slip_mps`` [m/s]: the true contact slip
      speed's mean and maximum; ``slipping_fraction`` [-]: the fraction of periods in
      which it exceeds :data:`SLIPPING_CONTACT_SPEED`. None without truth.

    Args:
        slip: (N, 8) estimated slip ratios [-], joint order.
        torques: (N, 8) commands [N m].
        subset: (N, 8) joints used by the estimator.
        contact_slip: (N, 4) true contact slip speed per wheel [m/s], or None.
    """
    mean_slip = mean_abs_slip(slip)
    max_slip = np.abs(slip).max(axis=0).tolist()
    left_out = (~np.asarray(subset, dtype=bool)).mean(axis=0).tolist()
    rms = torque_rms(torques).tolist()
    if contact_slip is not None:
        contact_slip = np.asarray(contact_slip)
        mean_contact = contact_slip.mean(axis=0).tolist()
        max_contact = contact_slip.max(axis=0).tolist()
        slipping = (contact_slip > SLIPPING_CONTACT_SPEED).mean(axis=0).tolist()
    wheels: dict[str, dict[str, float | None]] = {}
    for wheel in range(N_CASTERS):
        roll, steer = 2 * wheel, 2 * wheel + 1
        wheels[str(wheel + 1)] = {
            "mean_abs_slip_roll": mean_slip[roll],
            "mean_abs_slip_steer": mean_slip[steer],
            "max_abs_slip_roll": max_slip[roll],
            "max_abs_slip_steer": max_slip[steer],
            "left_out_roll": left_out[roll],
            "left_out_steer": left_out[steer],
            "torque_rms_nm_roll": rms[roll],
            "torque_rms_nm_steer": rms[steer],
            "mean_contact_slip_mps": None if contact_slip is None else mean_contact[wheel],
            "max_contact_slip_mps": None if contact_slip is None else max_contact[wheel],
            "slipping_fraction": None if contact_slip is None else slipping[wheel],
        }
    return wheels
