"""Paper-style figures from experiment runs (PNG, matplotlib's Agg backend).

* ``path.png``: desired vs actual path per mode (paper figs. 5a, 6a).
* ``slip.png``: wheel 1's estimated slip ratios over time per mode (figs. 5b, 6b).
* ``error.png``: tracking error E(t) (eq. 26) per mode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from allocator.evaluation.metrics import error_statistics, mean_abs_slip
from allocator.evaluation.run_record import RunRecord
from allocator.extras import needs_extra

with needs_extra("plot", "allocator.plot (the figures)"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


def _decimate(n: int, target: int = 4000) -> slice:
    return slice(None, None, max(1, n // target))


def _truth(record: RunRecord) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The record's true pose (n, 3) and E(t) (n,) [m].

    Raises:
        ValueError: the record has no truth (the callers check that first)."""
    if record.actual is None or record.error is None:
        raise ValueError(f"{record.mode}: the record has no truth (actual pose, E(t))")
    return record.actual, record.error


def write_figures(records: list[RunRecord], out: Path, title: str) -> list[Path]:
    """Write the three figures for ``records`` into ``out``; return their paths.

    Every record needs its truth (``actual``, hence ``error``)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    n = len(records)

    fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n), sharex=True, squeeze=False)
    for ax, rec in zip(axes[:, 0], records, strict=False):
        s = _decimate(len(rec.time))
        ax.plot(rec.desired[s, 0], rec.desired[s, 1], "k--", lw=1, label="desired")
        actual, error = _truth(rec)
        ax.plot(actual[s, 0], actual[s, 1], lw=1.2, label="actual (truth)")
        ax.plot(rec.estimated[s, 0], rec.estimated[s, 1], lw=0.8, alpha=0.7, label="estimated")
        mean_error = error_statistics(error)["mean_error_m"]
        ax.set_title(f"{rec.mode}: mean E = {100 * mean_error:.2f} cm", fontsize=9)
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("x [m]")
    fig.suptitle(f"{title}: desired vs actual path")
    fig.tight_layout()
    paths.append(out / "path.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=True, squeeze=False)
    for ax, rec in zip(axes[:, 0], records, strict=False):
        s = _decimate(len(rec.time))
        ax.plot(rec.time[s], rec.slip[s, 0], lw=0.8, label="roll_1")
        ax.plot(rec.time[s], rec.slip[s, 1], lw=0.8, label="steer_1")
        ax.set_ylabel("slip ratio")
        roll, steer = mean_abs_slip(rec.slip)[:2]
        ax.set_title(f"{rec.mode}: wheel 1 mean |s| roll {roll:.2f}, steer {steer:.2f}", fontsize=9)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{title}: estimated slip ratio of wheel 1")
    fig.tight_layout()
    paths.append(out / "slip.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for rec in records:
        s = _decimate(len(rec.time))
        error = _truth(rec)[1]
        mean_error = error_statistics(error)["mean_error_m"]
        ax.plot(rec.time[s], 100 * error[s], lw=1, label=f"{rec.mode} ({100 * mean_error:.2f} cm)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("E(t) [cm]")
    ax.set_title(f"{title}: tracking error (eq. 26)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "error.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def write_wheel_slip(record: RunRecord, out: Path, title: str) -> Path:
    """``wheel_slip.png``: where each wheel slipped. One panel per wheel: the true
    path coloured by that wheel's estimated slip, max(|s_roll|, |s_steer|) [-].

    ``record`` needs ``actual`` (N, 3) poses in W and ``slip`` (N, 8) in joint order
    (a :class:`~allocator.evaluation.run_record.RunRecord` with its truth)."""
    out.mkdir(parents=True, exist_ok=True)
    actual = _truth(record)[0]
    s = _decimate(len(actual))
    slip = np.abs(np.asarray(record.slip)[s]).reshape(-1, 4, 2).max(axis=2)  # (n, wheel)
    top = max(float(slip.max()), 1e-6)
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), layout="constrained")
    for wheel, ax in enumerate(axes.flat):
        points = ax.scatter(
            actual[s, 0],
            actual[s, 1],
            c=slip[:, wheel],
            s=2,
            cmap="viridis",
            vmin=0.0,
            vmax=top,
        )
        ax.set_title(
            f"wheel {wheel + 1}: mean {slip[:, wheel].mean():.3f}, max {slip[:, wheel].max():.3f}",
            fontsize=9,
        )
        ax.set_aspect("equal", adjustable="datalim")
    for ax in axes[-1]:
        ax.set_xlabel("x [m]")
    for ax in axes[:, 0]:
        ax.set_ylabel("y [m]")
    fig.colorbar(points, ax=axes, label="estimated |slip ratio|, max of roll and steer")
    fig.suptitle(f"{title}: where each wheel slipped (true path)")
    path = out / "wheel_slip.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
