"""A campaign's report from its table: ``report.md`` and the figures (PNG, matplotlib's
Agg backend, as :mod:`allocator.plot.figures`).

* ``report.md``: the runs, the mean tracking error per scenario and mode with its
  95 % interval over seeds, the paired differences between modes, the failed runs.
* ``error.png``: mean E per scenario (and parameter set) and mode, interval bars and
  the seeds' values as dots.
* ``paired.png``: the paired differences (``qp - pinv`` ...) with their intervals.
* ``sweep-<axis>.png``: mean E against each parameter axis, one line per mode
  (averaged over the other axes' values when there are several).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from allocator.extras import needs_extra
from sim.campaign.stats import (
    ModeSummary,
    PairedDifference,
    axis_values,
    groups,
    mean_interval,
    modes_of,
    paired_differences,
    summarize,
)
from sim.oracle import ORACLE, ORACLE_LABEL

with needs_extra("plot", "sim.campaign.report (the figures)"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

Rows = Sequence[Mapping[str, Any]]
#: at most this many failed runs are listed in the report
LISTED_FAILURES = 20
#: the error figure goes to a log scale when the largest mean is this many times the smallest
LOG_SPAN = 30.0


def _cm(x: float) -> str:
    """``x`` [m] in cm with 3 decimals (a tenth of a millimetre): the modes that use the
    subset estimator differ by hundredths of a cm."""
    return "–" if math.isnan(x) else f"{100 * x:.3f}"


def _table(columns: list[tuple[str, str]], rows: list[list[str]]) -> str:
    """A markdown table: ``columns`` as (title, "l" or "r"), then the rows' cells."""
    lines = [
        "| " + " | ".join(title for title, _ in columns) + " |",
        "|" + "|".join("---:" if align == "r" else "---" for _, align in columns) + "|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def group_label(scenario: str, parameters: str) -> str:
    """``paper`` or ``paper, controller.qp.slip=20``."""
    values = json.loads(parameters or "{}")
    return ", ".join([scenario, *(f"{k}={_value(v)}" for k, v in values.items())])


def _value(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else json.dumps(v)


def summary_markdown(rows: Rows) -> str:
    """The report's Markdown (no figure links; :func:`write_report` adds them)."""
    campaign = rows[0].get("campaign") or "campaign"
    status = {s: sum(r["status"] == s for r in rows) for s in ("ok", "error", "timeout")}
    seeds = sorted({r["seed"] for r in rows})
    durations = sorted({r["duration_s"] for r in rows})
    axes = axis_values(rows)
    scenarios = ", ".join(dict.fromkeys(r["scenario"] for r in rows))
    lines = [
        f"# Campaign {campaign}",
        "",
        f"{len(rows)} runs ({status['ok']} finished, {status['error']} failed, "
        f"{status['timeout']} timed out): scenarios {scenarios}; "
        f"modes {', '.join(modes_of(rows))}; {len(seeds)} seeds "
        f"({_seed_list(seeds)}); {', '.join(f'{d:g}' for d in durations)} s simulated"
        + (
            "; parameters "
            + "; ".join(f"{k} = {', '.join(_value(v) for v in vs)}" for k, vs in axes.items())
            if axes
            else ""
        )
        + ".",
        "",
        "## Mean tracking error over seeds",
        "",
        "E(t) of eq. (26) averaged over each run, then over the seeds: the mean, its 95 % "
        "interval (Student's t over the seeds) and the seeds' standard deviation.",
        "",
    ]
    summaries = summarize(rows)
    lines.append(
        _table(
            [
                ("scenario", "l"),
                ("mode", "l"),
                ("seeds", "r"),
                ("mean E [cm]", "r"),
                ("95 % interval [cm]", "r"),
                ("std [cm]", "r"),
                ("failed", "r"),
            ],
            [
                [
                    group_label(s.scenario, s.parameters),
                    ORACLE_LABEL if s.mode == ORACLE else s.mode,
                    f"{s.value.n}",
                    _cm(s.value.mean),
                    f"{_cm(s.value.low)} – {_cm(s.value.high)}",
                    _cm(s.value.std),
                    f"{s.failed}",
                ]
                for s in summaries
            ],
        )
    )
    lines += _seed_notes(summaries)
    lines += _bound_section(summaries)
    paired = paired_differences(rows)
    if paired:
        lines += [
            "",
            "## Paired differences",
            "",
            "Mode minus baseline seed by seed (both modes on the same terrain and noise), "
            "the mean difference with its 95 % interval; negative is better for the mode. "
            "An interval that excludes 0 is a significant difference at that level.",
            "",
            _table(
                [
                    ("scenario", "l"),
                    ("difference", "l"),
                    ("seeds", "r"),
                    ("mean [cm]", "r"),
                    ("95 % interval [cm]", "r"),
                    ("mode better on", "r"),
                    ("significant", "l"),
                ],
                [
                    [
                        group_label(p.scenario, p.parameters),
                        f"{p.mode} − {p.baseline}",
                        f"{p.difference.n}",
                        _cm(p.difference.mean),
                        f"{_cm(p.difference.low)} – {_cm(p.difference.high)}",
                        f"{100 * p.better_fraction:.0f} % of seeds",
                        _significance(p),
                    ]
                    for p in paired
                ],
            ),
        ]
    failures = [r for r in rows if r["status"] != "ok"]
    if failures:
        lines += ["", "## Failed runs", ""]
        lines += [
            f"- {group_label(r['scenario'], r.get('parameters') or '{}')}, seed {r['seed']}, "
            f"{r['mode']}: {r['status']}: {r.get('error') or ''}"
            for r in failures[:LISTED_FAILURES]
        ]
        if len(failures) > LISTED_FAILURES:
            lines.append(
                f"- and {len(failures) - LISTED_FAILURES} more (the table's `error` column)"
            )
    return "\n".join(lines) + "\n"


def _bound_section(summaries: list[ModeSummary]) -> list[str]:
    """Each mode's mean E over the oracle's (the bound, :mod:`sim.oracle`) per scenario,
    when the campaign ran the oracle; none otherwise."""
    bounds = {(s.scenario, s.parameters): s.value.mean for s in summaries if s.mode == ORACLE}
    cells = [
        [
            group_label(s.scenario, s.parameters),
            s.mode,
            _ratio(s.value.mean, bounds[(s.scenario, s.parameters)]),
        ]
        for s in summaries
        if s.mode != ORACLE and (s.scenario, s.parameters) in bounds
    ]
    if not cells:
        return []
    return [
        "",
        "## Against the oracle bound",
        "",
        f"Each mode's mean E over the {ORACLE_LABEL}'s, on the same scenario and seeds: the "
        "oracle is the qp mode's law and QP fed the plant's true pose, twist, slip and "
        "per-wheel mu (simulation only), the bound no encoder-only mode can beat, not a "
        "product mode.",
        "",
        _table([("scenario", "l"), ("mode", "l"), ("mean E / oracle's", "r")], cells),
    ]


def _ratio(value: float, bound: float) -> str:
    """``value / bound`` with 2 decimals, ``–`` when either is unknown or the bound is 0."""
    if math.isnan(value) or math.isnan(bound) or bound == 0.0:
        return "–"
    return f"{value / bound:.2f}"


def _seed_list(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds))


def _significance(p: PairedDifference) -> str:
    if math.isnan(p.difference.low):
        return "–"
    if p.difference.high < 0.0:
        return f"yes, {p.mode} better"
    if p.difference.low > 0.0:
        return f"yes, {p.baseline} better"
    return "no"


def _seed_notes(summaries: list[ModeSummary]) -> list[str]:
    """A note per scenario whose seeds all gave identical results."""
    by_group: dict[tuple[str, str], list[ModeSummary]] = {}
    for s in summaries:
        by_group.setdefault((s.scenario, s.parameters), []).append(s)
    notes = [
        f"- {group_label(*group)}: identical results across seeds in every mode: this "
        "scenario has no randomness the seed drives (no random terrain, no encoder "
        "noise), so its seeds repeat one run and its interval is not a spread."
        for group, members in by_group.items()
        if all(m.seeds_identical for m in members)
    ]
    return ["", *notes] if notes else []


def write_report(rows: Rows, out: str | Path) -> list[Path]:
    """Write ``report.md`` and the figures into ``out``; return their paths."""
    if not rows:
        raise ValueError("a report needs at least one row")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = [error_figure(rows, out / "error.png")]
    if paired_differences(rows):
        figures.append(paired_figure(rows, out / "paired.png"))
    for axis, values in axis_values(rows).items():
        if len(values) > 1:
            figures.append(sweep_figure(rows, axis, out / f"sweep-{_slug(axis)}.png"))
    text = summary_markdown(rows)
    text += "\n## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in figures)
    report = out / "report.md"
    report.write_text(text)
    return [report, *figures]


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", key)


def error_figure(rows: Rows, path: Path) -> Path:
    """Mean E per group and mode: a marker at the mean with the 95 % interval as error
    bars, each seed's run as a small dot; a log scale when the means span more than
    :data:`LOG_SPAN` (the naive mode's tens of cm beside the others' tenths)."""
    summaries = {(s.scenario, s.parameters, s.mode): s for s in summarize(rows)}
    labels = groups(rows)
    modes = modes_of(rows)
    means = [100 * s.value.mean for s in summaries.values() if s.value.n]
    log = bool(means) and min(means) > 0 and max(means) > LOG_SPAN * min(means)
    width = 0.8 / len(modes)
    fig, ax = plt.subplots(figsize=(max(6.0, 2.0 + 1.1 * len(labels) * len(modes) * 0.5), 4.2))
    for j, mode in enumerate(modes):
        color = f"C{j}"
        x = np.arange(len(labels)) + (j - (len(modes) - 1) / 2) * width
        for xi, group in zip(x, labels, strict=True):
            seeds = [
                100 * r["mean_error_m"]
                for r in rows
                if (r["scenario"], r.get("parameters") or "{}") == group
                and r["mode"] == mode
                and r["status"] == "ok"
            ]
            jitter = np.linspace(-0.25, 0.25, len(seeds)) * width if len(seeds) > 1 else 0.0
            ax.scatter(xi + jitter, seeds, s=9, color=color, alpha=0.45, linewidth=0, zorder=2)
            s = summaries.get((*group, mode))
            if s is None or s.value.n == 0:
                continue
            v = s.value
            mean = 100 * v.mean
            low, high = (100 * (v.mean - v.low), 100 * (v.high - v.mean)) if v.n > 1 else (0, 0)
            if log:
                low = min(low, 0.95 * mean)  # a t interval may reach below 0
            ax.errorbar(
                xi,
                mean,
                yerr=[[low], [high]],
                fmt="o",
                color=color,
                ms=6,
                capsize=4,
                lw=1.3,
                zorder=3,
                label=mode if group == labels[0] else None,
            )
    if log:
        ax.set_yscale("log")
    ax.set_xticks(np.arange(len(labels)), [group_label(*g) for g in labels], fontsize=8)
    ax.set_xlim(-0.6, len(labels) - 0.4)
    ax.set_ylabel("mean E [cm]" + (" (log scale)" if log else ""))
    ax.set_title(
        f"{rows[0].get('campaign') or 'campaign'}: mean tracking error (eq. 26) per mode\n"
        "95 % interval over seeds; a dot per seed",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def paired_figure(rows: Rows, path: Path) -> Path:
    """Each paired difference's mean and 95 % interval, one row per group and pair."""
    paired = paired_differences(rows)
    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.45 * len(paired)))
    y = np.arange(len(paired))[::-1]
    for yi, p in zip(y, paired, strict=True):
        d = p.difference
        ax.errorbar(
            100 * d.mean,
            yi,
            xerr=[[100 * (d.mean - d.low)], [100 * (d.high - d.mean)]] if d.n > 1 else None,
            fmt="o",
            color="C0" if d.mean < 0 else "C3",
            capsize=4,
        )
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(
        y,
        [
            f"{group_label(p.scenario, p.parameters)}: {p.mode} − {p.baseline} "
            f"({100 * p.better_fraction:.0f} % better)"
            for p in paired
        ],
        fontsize=8,
    )
    ax.set_xlabel("difference of mean E [cm] (negative: the mode is better)")
    ax.set_title("paired differences over seeds, 95 % interval", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_figure(rows: Rows, axis: str, path: Path) -> Path:
    """Mean E against the values of ``axis``, one line per mode and a panel per
    scenario, the 95 % interval as a band (over seeds and the other axes' values)."""
    values = axis_values(rows)[axis]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if numeric:
        values = sorted(values)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    fig, axes = plt.subplots(
        1, len(scenarios), figsize=(5.5 * len(scenarios), 3.8), squeeze=False, sharey=True
    )
    for ax, scenario in zip(axes[0], scenarios, strict=True):
        for mode in modes_of(rows):
            stats = []
            for value in values:
                samples = [
                    r["mean_error_m"]
                    for r in rows
                    if r["scenario"] == scenario
                    and r["mode"] == mode
                    and r["status"] == "ok"
                    and json.loads(r.get("parameters") or "{}").get(axis) == value
                ]
                stats.append(mean_interval(samples))
            x = np.array(values, dtype=float) if numeric else np.arange(len(values))
            mean = np.array([100 * s.mean for s in stats])
            ax.plot(x, mean, "o-", label=mode, lw=1.2, ms=4)
            low = np.array([100 * s.low for s in stats])
            high = np.array([100 * s.high for s in stats])
            ax.fill_between(x, low, high, alpha=0.2)
        if numeric and min(values) > 0 and max(values) >= 10 * min(values):
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(np.arange(len(values)), [_value(v) for v in values], fontsize=8)
        ax.set_xlabel(axis)
        ax.set_title(scenario, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("mean E [cm]")
    axes[0, 0].legend(fontsize=8)
    others = len(axis_values(rows)) > 1
    fig.suptitle(
        f"mean E against {axis}, 95 % interval"
        + (" (averaged over the other axes)" if others else ""),
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
