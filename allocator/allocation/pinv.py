"""Pseudo-inverse allocation with the slip-driven null-space term (eq. 19, 24, 25).

.. math::

    \\tau = (C^T)^+ F + N K_1 S, \\qquad N = I - (C^T)^+ C^T

``(C^T)^+ = C (C^T C)^{-1}`` is the minimum-norm right inverse of ``C^T`` (C has
full column rank); N projects onto the 5-dimensional null space of ``C^T``, so the
slip term changes internal forces only and ``C^T tau = F`` is kept.

Sign of K_1: the estimator's slip ratio has the sign of the excess joint rate,
which is the sign of the torque that spun the joint up. ``K_1 = -diag(k)`` with
``k >= 0`` therefore lowers a slipping joint's torque magnitude.

Step limit (our addition): a constant K_1 overshoots where the torque is small
(``|k s|`` larger than ``|tau|``), reversing the slipping joint's torque instead of
reducing it. The null-space term is therefore scaled by the largest
``alpha in [0, 1]`` that reverses no slipping joint's torque; the paper's law is
unchanged wherever it does what it states ("the desired torque should be reduced").
Only joints whose slip ratio exceeds ``SLIPPING`` = 0.05 count.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from allocator.linalg import solve_normal


def min_norm_torques(jac: NDArray[np.float64], wrench: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(C^T)^+ F``: the least-norm tau with ``C^T tau = F``; ``jac`` is C (8, 3)."""
    return jac @ solve_normal(jac, wrench)


def null_space_term(
    jac: NDArray[np.float64], slip: NDArray[np.float64], gain: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``N K_1 S`` with ``K_1 = -diag(gain)``: (8,) torques [N m] in the null space of C^T.

    Args:
        jac: C (8, 3).
        slip: (8,) slip ratios [-].
        gain: (8,) k >= 0 [N m per unit slip].
    """
    raw = -gain * slip
    return raw - jac @ solve_normal(jac, jac.T @ raw)


SLIPPING = 0.05  # [-] slip ratio above which a joint counts as slipping for the step limit


def limit_null_step(
    base: NDArray[np.float64], step: NDArray[np.float64], slip: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Scale ``step`` (in the null space) so that no slipping joint's torque in
    ``base + step`` changes sign: the term may reduce a torque to zero, not reverse it.
    A joint slips if ``|s| > SLIPPING``: estimated slip is never exactly zero, and
    noise-level slips on lightly loaded joints must not switch the term off."""
    opposing = (np.abs(slip) > SLIPPING) & (base * step < 0.0)
    if not opposing.any():
        return step
    alpha = min(1.0, float((np.abs(base[opposing]) / np.abs(step[opposing])).min()))
    return alpha * step


def saturate(
    torques: NDArray[np.float64], feedforward: NDArray[np.float64], limits: NDArray[np.float64]
) -> tuple[NDArray[np.float64], bool]:
    """``alpha * torques + feedforward`` within ``|tau_j| <= limit_j``, with the largest
    ``alpha`` in [0, 1] that fits: the allocated part is scaled uniformly, which keeps
    the direction of the delivered wrench. Returns the torques and whether alpha < 1.
    (A feedforward beyond a limit on its own is clipped.) Torques [N m], limits > 0.

    Never returns a non-finite or out-of-limit torque: if ``torques`` has a non-finite
    entry, alpha = 0 (the clipped feedforward alone, NaN entries of it zeroed)."""
    total = torques + feedforward
    if (np.abs(total) <= limits).all():  # False for any NaN
        return total, False
    feedforward = np.nan_to_num(feedforward, nan=0.0)  # +-inf: the largest floats, clipped below
    if not np.isfinite(torques).all():  # nothing to scale: allocate nothing (alpha = 0)
        return np.clip(feedforward, -limits, limits), True
    headroom = np.maximum(limits - np.sign(torques) * feedforward, 0.0)
    with np.errstate(divide="ignore", over="ignore"):
        alpha = min(
            1.0, float(np.min(np.where(torques != 0.0, headroom / np.abs(torques), np.inf)))
        )
    return np.clip(alpha * torques + feedforward, -limits, limits), True
