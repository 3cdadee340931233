"""Figures of experiment runs (PNG, matplotlib's Agg backend), drawn so that modes whose
errors differ by millimetres can be told apart and every wheel is shown.

* ``path.png``: the whole path (the desired one and every mode's true one, figs. 5a,
  6a), then per mode the position error of the true pose against the desired one in
  the path's frame (along and across the path [mm]) and the truth's distance from the
  estimate across the path (the dead-reckoning drift, which the controller cannot
  see: where it overlays the error, the error is the drift). The residual panels
  share one y-scale (the most modes whose residuals are within a factor
  :data:`OWN_SCALE_RATIO` of each other); another mode gets its own, said in red in
  its title.
* ``slip.png``: the estimated slip ratios of every wheel (roll and steer) over time, a
  panel per mode and wheel (figs. 5b, 6b), all on one symmetric-log y-scale with the
  estimator's clip (``EstimatorConfig.slip_max``) drawn and said.
* ``error.png``: E(t) (eq. 26) of every mode on a log scale, and each mode's mean and
  maximum E beside it.
* ``wheel_slip.png`` (one run): a time strip per wheel of its estimated |slip ratio|
  and of its true contact slip speed, on log colour scales, and the true path with the
  places where each wheel slipped marked.
* ``mu.png`` (one run): each wheel's friction estimate against the true friction, with
  the periods in which the wheel truly slipped shaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocator.control.modes import CONTROLLER_MODES
from allocator.estimation.estimator import EstimatorConfig
from allocator.evaluation.metrics import SLIPPING_CONTACT_SPEED, error_statistics
from allocator.evaluation.run_record import RunRecord
from allocator.extras import needs_extra
from allocator.model.kinematics import N_CASTERS

with needs_extra("plot", "allocator.plot (the figures)"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.lines import Line2D

#: the estimator's default clip of the slip ratios [-] (each figure takes the run's)
DEFAULT_SLIP_MAX = EstimatorConfig.slip_max
#: panels of ``path.png`` whose residuals are within this factor share a y-scale [-]
OWN_SCALE_RATIO = 10.0
#: below this E [m] the log axes of ``error.png`` stop (10 um)
ERROR_FLOOR = 1e-5
#: estimated |slip ratio| at which ``wheel_slip.png`` marks a place on the path [-]
SLIP_MARK = 0.1
#: the lowest |slip ratio| coloured on ``wheel_slip.png`` (encoder noise is ~0.002) [-]
SLIP_STRIP_FLOOR = 1e-2
#: the linear part of the symmetric-log slip axis, +-SLIP_LINEAR [-]
SLIP_LINEAR = 0.1
DPI = 110


def _decimate(n: int, target: int = 4000) -> slice:
    return slice(None, None, max(1, n // target))


def _mode_colours(records: list[RunRecord]) -> list[str]:
    """A colour per record, the same for a mode in every figure and every run: the
    mode's place in :data:`CONTROLLER_MODES` (naive C0, pd C1, pinv C2, qp C3), other
    names after them."""
    known = [str(mode) for mode in CONTROLLER_MODES]
    others = [rec.mode for rec in records if rec.mode not in known]
    places = [
        known.index(rec.mode) if rec.mode in known else len(known) + others.index(rec.mode)
        for rec in records
    ]
    return [f"C{place % 10}" for place in places]


def _truth(record: RunRecord) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The record's true pose (n, 3) and E(t) (n,) [m].

    Raises:
        ValueError: the record has no truth (the callers check that first)."""
    if record.actual is None or record.error is None:
        raise ValueError(f"{record.mode}: the record has no truth (actual pose, E(t))")
    return record.actual, record.error


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def path_frame_error(
    desired: NDArray[np.float64], actual: NDArray[np.float64], of: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """(N, 2) position error of ``actual`` against ``of`` (default ``desired``) in the
    desired path's frame [m]: along the direction of travel and across it (positive
    to the left).

    The direction is that of the desired positions' finite differences; where the
    reference stands still the last direction is kept (world x before any motion).

    Args:
        desired: (N, >= 2) desired positions in W [m], which set the frame.
        actual: (N, >= 2) positions in W [m] (the true ones, or the estimated ones).
        of: (N, >= 2) the positions ``actual`` is measured from, in W [m].
    """
    desired, actual = np.asarray(desired)[:, :2], np.asarray(actual)[:, :2]
    origin = desired if of is None else np.asarray(of)[:, :2]
    step = np.gradient(desired, axis=0) if len(desired) > 1 else np.zeros_like(desired)
    length = np.hypot(step[:, 0], step[:, 1])
    moving = length > 1e-12
    index = np.maximum.accumulate(np.where(moving, np.arange(len(desired)), -1))
    tangent = np.tile([1.0, 0.0], (len(desired), 1))
    known = index >= 0
    tangent[known] = step[index[known]] / length[index[known], None]
    delta = actual - origin
    along = (delta * tangent).sum(axis=1)
    across = tangent[:, 0] * delta[:, 1] - tangent[:, 1] * delta[:, 0]
    return np.column_stack([along, across])


def shared_scale_groups(spans: list[float], ratio: float = OWN_SCALE_RATIO) -> list[bool]:
    """Which panels share the common y-scale: the largest set of panels whose spans lie
    within a factor ``ratio`` of each other (of equal sets, the one of smaller spans);
    the others get their own scale."""
    if not spans:
        return []
    floor = 1e-12
    low = [max(span, floor) for span in spans]
    counts = [sum(base <= span <= ratio * base for span in low) for base in low]
    best = max(counts)
    base = min(b for b, count in zip(low, counts, strict=True) if count == best)
    return [base <= span <= ratio * base for span in low]


def _path_figure(records: list[RunRecord], out: Path, title: str) -> Path:
    n = len(records)
    fig = plt.figure(figsize=(10, 2.6 + 2.0 * n), layout="constrained")
    grid = fig.add_gridspec(n + 1, 1, height_ratios=[1.6] + [1.0] * n)
    whole = fig.add_subplot(grid[0])
    first = records[0]
    whole.plot(first.desired[:, 0], first.desired[:, 1], "k--", lw=1.2, label="desired")
    colours = _mode_colours(records)
    residuals, drifts = [], []
    for index, rec in enumerate(records):
        s = _decimate(rec.frames)
        actual, error = _truth(rec)
        mean_error = error_statistics(error)["mean_error_m"]
        whole.plot(
            actual[s, 0],
            actual[s, 1],
            lw=1.0,
            color=colours[index],
            label=f"{rec.mode} ({100 * mean_error:.2f} cm)",
        )
        residuals.append(1000 * path_frame_error(rec.desired, actual))  # [mm]
        # across only: along the path, a record's estimate may lag its truth by a
        # period (in process: the pose fed back vs the truth after the step), v dt
        drifts.append(1000 * path_frame_error(rec.desired, actual, of=rec.estimated)[:, 1])
    whole.set_aspect("equal", adjustable="datalim")
    whole.set_xlabel("x [m]")
    whole.set_ylabel("y [m]")
    whole.set_title("the whole path: desired and each mode's true path", fontsize=9)
    whole.legend(fontsize=8, loc="upper right", ncol=min(n + 1, 5))

    spans = [
        float(np.nanmax(np.abs(np.column_stack([r, d])), initial=0.0))
        for r, d in zip(residuals, drifts, strict=True)
    ]
    shared = shared_scale_groups(spans)
    limit = 1.08 * max([span for span, on in zip(spans, shared, strict=True) if on] + [1e-3])
    axes: list[Any] = []
    for index, rec in enumerate(records):
        ax = fig.add_subplot(grid[index + 1], sharex=axes[0] if axes else None)
        axes.append(ax)
        s = _decimate(rec.frames)
        colour = colours[index]
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.plot(rec.time[s], residuals[index][s, 1], lw=1.3, color=colour)
        ax.plot(rec.time[s], residuals[index][s, 0], lw=1.0, color=colour, ls="--")
        ax.plot(rec.time[s], drifts[index][s], lw=0.9, color="k", ls=":")
        scale = (
            "" if shared[index] else f"; own y-scale, {spans[index] / limit:.2g}x the shared one"
        )
        ax.set_title(
            f"{rec.mode}: true position - desired [mm], mean E {100 * _truth(rec)[1].mean():.2f} cm"
            + scale,
            fontsize=9,
            color="k" if shared[index] else "C3",
        )
        if shared[index]:
            ax.set_ylim(-limit, limit)
        ax.set_ylabel("[mm]")
        if index < n - 1:
            ax.tick_params(labelbottom=False)
    proxies = [
        Line2D([], [], color="0.3", lw=1.3, label="across the path (left +)"),
        Line2D([], [], color="0.3", lw=1.0, ls="--", label="along the path (ahead +)"),
        Line2D(
            [], [], color="k", lw=0.9, ls=":", label="true - estimated position, across (the drift)"
        ),
    ]
    fig.legend(handles=proxies, fontsize=8, loc="outside lower center", ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title}: path and position error (true pose, path frame)")
    return _save(fig, out / "path.png")


def _slip_figure(records: list[RunRecord], out: Path, title: str, slip_max: float) -> Path:
    n = len(records)
    fig, axes = plt.subplots(
        n,
        N_CASTERS,
        figsize=(14, 1.1 + 1.9 * n),
        sharex=True,
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    decades = np.arange(np.floor(np.log10(SLIP_LINEAR)), np.floor(np.log10(slip_max)) + 1)
    ticks = sorted({0.0, *(10.0**decades), *(-(10.0**decades)), slip_max, -slip_max})
    for row, rec in enumerate(records):
        s = _decimate(rec.frames, 3000)
        slip = np.asarray(rec.slip)
        for wheel in range(N_CASTERS):
            ax = axes[row, wheel]
            roll, steer = slip[:, 2 * wheel], slip[:, 2 * wheel + 1]
            for value in (-slip_max, slip_max):
                ax.axhline(value, color="0.5", lw=0.7, ls="--")
            ax.plot(rec.time[s], roll[s], lw=0.8, color="C0", label=f"roll (s_{2 * wheel + 1})")
            ax.plot(rec.time[s], steer[s], lw=0.8, color="C1", label=f"steer (s_{2 * wheel + 2})")
            clipped = float((np.abs(slip[:, 2 * wheel : 2 * wheel + 2]) >= slip_max).mean())
            peak = float(np.nanmax(np.abs(slip[:, 2 * wheel : 2 * wheel + 2]), initial=0.0))
            note = f", at clip {100 * clipped:.1f} %" if clipped > 0 else ""
            ax.set_title(
                f"{rec.mode}, wheel {wheel + 1}: mean |s| {np.abs(roll).mean():.3f} / "
                f"{np.abs(steer).mean():.3f}, max {peak:.2g}{note}",
                fontsize=8,
            )
            ax.set_yscale("symlog", linthresh=SLIP_LINEAR)
            ax.set_ylim(-1.6 * slip_max, 1.6 * slip_max)
            ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
            ax.grid(True, axis="y", lw=0.3, alpha=0.5)
        axes[row, 0].set_ylabel("slip ratio [-]")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="lower left", ncol=2)
    axes[0, 0].annotate(
        f"clip +{slip_max:g}",
        (0.99, slip_max),
        xycoords=("axes fraction", "data"),
        xytext=(0, -2),
        textcoords="offset points",
        ha="right",
        va="top",
        fontsize=7,
        color="0.4",
    )
    fig.suptitle(
        f"{title}: estimated slip ratio of every wheel (mean |s| roll / steer); "
        f"the estimator clips at ±{slip_max:g} (dashed); y linear within ±{SLIP_LINEAR:g}, "
        "log beyond"
    )
    return _save(fig, out / "slip.png")


def _error_figure(records: list[RunRecord], out: Path, title: str) -> Path:
    fig, (ax, bars) = plt.subplots(
        1,
        2,
        figsize=(12, 4.0),
        gridspec_kw={"width_ratios": [3.2, 1.0]},
        sharey=True,
        layout="constrained",
    )
    colours = _mode_colours(records)
    means, maxima = [], []
    for index, rec in enumerate(records):
        s = _decimate(rec.frames)
        error = _truth(rec)[1]
        stats = error_statistics(error)
        means.append(stats["mean_error_m"])
        maxima.append(stats["max_error_m"])
        ax.plot(
            rec.time[s],
            100 * np.maximum(error[s], ERROR_FLOOR),
            lw=0.9,
            color=colours[index],
            label=f"{rec.mode} (mean {100 * stats['mean_error_m']:.3f} cm)",
        )
    ax.set_yscale("log")
    top = max([*maxima, ERROR_FLOOR])
    ax.set_ylim(100 * ERROR_FLOOR, 100 * top * 2.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("E(t) [cm], log scale")
    ax.grid(True, which="major", lw=0.4, alpha=0.6)
    ax.grid(True, which="minor", axis="y", lw=0.2, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(
        f"E(t) (eq. 26; floored at {1e6 * ERROR_FLOOR:.0f} µm for the log scale)", fontsize=9
    )

    positions = np.arange(len(records))
    bars.scatter(positions, 100 * np.asarray(means), s=60, color=colours, zorder=3)
    bars.scatter(
        positions,
        100 * np.asarray(maxima),
        s=60,
        marker="_",
        color=colours,
        zorder=3,
        linewidths=2,
    )
    for x, mean, peak in zip(positions, means, maxima, strict=True):
        bars.vlines(x, 100 * max(mean, ERROR_FLOOR), 100 * peak, color="0.6", lw=1)
        bars.annotate(
            f"{100 * mean:.3f}",
            (x, 100 * mean),
            xytext=(6, 0),
            textcoords="offset points",
            fontsize=8,
            va="center",
        )
    bars.set_xticks(positions, [rec.mode for rec in records])
    bars.set_xlim(-0.5, len(records) - 0.2)
    bars.grid(True, which="major", axis="y", lw=0.4, alpha=0.6)
    bars.set_title("mean (dot, cm) and max (bar) E", fontsize=9)
    bars.legend(
        handles=[
            Line2D([], [], color="0.4", marker="o", ls="", label="mean"),
            Line2D([], [], color="0.4", marker="_", ms=10, mew=2, ls="", label="max"),
        ],
        fontsize=8,
        loc="lower right",
    )
    fig.suptitle(f"{title}: tracking error")
    return _save(fig, out / "error.png")


def write_figures(
    records: list[RunRecord], out: Path, title: str, slip_max: float = DEFAULT_SLIP_MAX
) -> list[Path]:
    """Write ``path.png``, ``slip.png`` and ``error.png`` for ``records`` into ``out``;
    return their paths.

    Every record needs its truth (``actual``, hence ``error``).

    Args:
        slip_max: the estimator's clip of the slip ratios [-]
            (``EstimatorConfig.slip_max`` of the run), drawn and said on ``slip.png``.
    """
    out.mkdir(parents=True, exist_ok=True)
    return [
        _path_figure(records, out, title),
        _slip_figure(records, out, title, slip_max),
        _error_figure(records, out, title),
    ]


def write_wheel_slip(
    record: RunRecord, out: Path, title: str, slip_max: float = DEFAULT_SLIP_MAX
) -> Path:
    """``wheel_slip.png``: when and where each wheel slipped.

    Top: a time strip per wheel of its estimated |slip ratio| (max of roll and steer)
    on a log colour scale up to the estimator's clip ``slip_max``; below it, with
    truth, the same strip of its true contact slip speed [mm/s]. Bottom: the true path
    (grey) with the places where a wheel's estimated |s| exceeded :data:`SLIP_MARK`,
    a colour per wheel.

    ``record`` needs ``actual`` (N, 3) poses in W and ``slip`` (N, 8) in joint order
    (a :class:`~allocator.evaluation.run_record.RunRecord` with its truth)."""
    out.mkdir(parents=True, exist_ok=True)
    actual = _truth(record)[0]
    time = np.asarray(record.time)
    slip = np.abs(np.asarray(record.slip)).reshape(-1, N_CASTERS, 2).max(axis=2)  # (N, wheel)
    contact = record.contact_slip
    strips = 2 if contact is not None else 1
    fig = plt.figure(figsize=(11, 3.2 + 1.6 * strips), layout="constrained")
    grid = fig.add_gridspec(
        strips + 1, 2, height_ratios=[1.0] * strips + [2.4], width_ratios=[1, 0.02]
    )
    extent = (float(time[0]), float(time[-1]), N_CASTERS + 0.5, 0.5)
    wheels = [f"wheel {w + 1}" for w in range(N_CASTERS)]

    def strip(row: int, values: NDArray[np.float64], norm: LogNorm, label: str, what: str) -> Any:
        ax = fig.add_subplot(grid[row, 0])
        bins = max(1, len(values) // 2000)
        usable = len(values) // bins * bins
        binned = values[:usable].reshape(-1, bins, N_CASTERS).max(axis=1)  # keep each peak
        image = ax.imshow(
            np.clip(binned.T, norm.vmin, norm.vmax),
            aspect="auto",
            extent=extent,
            cmap="magma_r",
            norm=norm,
            interpolation="nearest",
        )
        ax.set_yticks(range(1, N_CASTERS + 1), wheels)
        ax.set_title(what, fontsize=9)
        ax.tick_params(labelbottom=row == strips - 1)
        if row == strips - 1:
            ax.set_xlabel("t [s]")
        fig.colorbar(image, cax=fig.add_subplot(grid[row, 1]), label=label)
        return ax

    strip(
        0,
        slip,
        LogNorm(SLIP_STRIP_FLOOR, slip_max),
        "|s| [-]",
        f"estimated |slip ratio| (max of roll and steer), log scale; the estimator clips at "
        f"{slip_max:g}",
    )
    if contact is not None:
        strip(
            1,
            1000 * np.asarray(contact),
            LogNorm(0.1, max(1000 * float(np.nanmax(contact)), 1.0)),
            "[mm/s]",
            f"true contact slip speed, log scale (a wheel slips above "
            f"{1000 * SLIPPING_CONTACT_SPEED:g} mm/s)",
        )

    ax = fig.add_subplot(grid[strips, :])
    ax.plot(actual[:, 0], actual[:, 1], color="0.75", lw=2.5, zorder=1, label="true path")
    markers = "os^D"
    for wheel in range(N_CASTERS):
        where = slip[:, wheel] > SLIP_MARK
        s = _decimate(int(where.sum()), 1500)
        ax.scatter(
            actual[where, 0][s],
            actual[where, 1][s],
            s=14,
            marker=markers[wheel],
            color=f"C{wheel}",
            alpha=0.7,
            zorder=2,
            label=f"wheel {wheel + 1} ({100 * where.mean():.1f} % of periods)",
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"where each wheel slipped: estimated |s| > {SLIP_MARK:g}", fontsize=9)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=5)
    fig.suptitle(f"{title} ({record.mode}): when and where each wheel slipped")
    return _save(fig, out / "wheel_slip.png")


def write_mu_estimate(record: RunRecord, out: Path, title: str) -> Path | None:
    """``mu.png``: each wheel's friction estimate (docs/estimator.md, "Friction") against
    the friction in effect (with truth), a panel per wheel on a log scale, with the
    periods in which the wheel truly slipped (contact slip above
    :data:`~allocator.evaluation.metrics.SLIPPING_CONTACT_SPEED`) shaded.

    Returns None (no figure) when the record has no estimate (the oracle, an old
    recording)."""
    if record.mu_estimate is None:
        return None
    out.mkdir(parents=True, exist_ok=True)
    time = np.asarray(record.time)
    keep = _decimate(len(time))
    estimate = np.asarray(record.mu_estimate)
    fig, axes = plt.subplots(N_CASTERS, 1, figsize=(10, 7.5), sharex=True, layout="constrained")
    for wheel, ax in enumerate(axes):
        if record.contact_slip is not None:
            slipping = record.contact_slip[:, wheel] > SLIPPING_CONTACT_SPEED
            ax.fill_between(
                time,
                0,
                1,
                where=slipping,
                transform=ax.get_xaxis_transform(),
                color="tab:red",
                alpha=0.15,
                linewidth=0,
                step="mid",
            )
        if record.mu_true is not None:
            ax.plot(time[keep], record.mu_true[keep, wheel], color="black", lw=1.2, label="true")
        ax.plot(time[keep], estimate[keep, wheel], color="tab:blue", lw=1.0, label="estimate")
        ax.set_yscale("log")
        ax.set_ylabel(f"wheel {wheel + 1}\nmu [-]")
        ax.grid(True, which="both", alpha=0.3)
    handles = [
        Line2D([], [], color="black", lw=1.2, label="true mu"),
        Line2D([], [], color="tab:blue", lw=1.0, label="estimated mu"),
        Line2D([], [], color="tab:red", alpha=0.3, lw=6, label="wheel truly slipping"),
    ]
    axes[0].legend(handles=handles, loc="lower right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title}: {record.mode}, friction estimate per wheel")
    return _save(fig, out / "mu.png")
