"""Statistics of a campaign's table: means over seeds with confidence intervals, and
paired differences between modes.

A run's outcome (e.g. the mean tracking error, eq. 26) is one sample per seed; the
seeds of a scenario and parameter set are independent draws of its randomness
(terrain, encoder noise). The interval of a mean over n seeds is Student's t,

.. math::

    \\bar x \\pm t_{0.975,\\,n-1}\\, s / \\sqrt n

(s the sample standard deviation; none for n = 1). Two modes run on the same seeds
see the same terrain, so their difference is taken seed by seed (a paired
comparison, which removes the scenario-to-seed variance both share): the interval
of the mean difference, and the fraction of seeds where the first mode is better
(smaller).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from allocator.control.modes import CONTROLLER_MODES

CONFIDENCE = 0.95
#: (mode, baseline) pairs compared seed by seed when both are in the table
DEFAULT_PAIRS = (("qp", "pinv"), ("pinv", "pd"), ("qp", "pd"))


@dataclass(frozen=True)
class Interval:
    """A mean over samples with its confidence interval.

    Attributes:
        mean: the sample mean.
        low, high: the interval's bounds (NaN for fewer than 2 samples).
        std: the sample standard deviation (ddof 1; NaN for fewer than 2).
        n: the number of samples.
    """

    mean: float
    low: float
    high: float
    std: float
    n: int

    @property
    def half_width(self) -> float:
        """``(high - low) / 2``."""
        return 0.5 * (self.high - self.low)


def mean_interval(values: Iterable[float], confidence: float = CONFIDENCE) -> Interval:
    """The mean of ``values`` with its t interval at ``confidence``."""
    x = np.asarray(list(values), dtype=float)
    n = len(x)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n < 2:
        return Interval(mean, math.nan, math.nan, math.nan, n)
    std = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * std / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, std, n)


@dataclass(frozen=True)
class ModeSummary:
    """One mode of one scenario and parameter set, over its seeds.

    Attributes:
        scenario, parameters: the group (``parameters`` as its canonical JSON).
        mode: the controller mode.
        value: the metric's mean over the seeds of the finished runs, with its interval.
        failed: runs of the group that ended with an error or a timeout.
        seeds_identical: more than one seed, and every seed gave the same value (the
            scenario has no randomness the seed drives).
    """

    scenario: str
    parameters: str
    mode: str
    value: Interval
    failed: int
    seeds_identical: bool


@dataclass(frozen=True)
class PairedDifference:
    """``mode - baseline`` seed by seed, in one scenario and parameter set.

    Attributes:
        difference: the mean difference over the seeds both finished, its interval.
        better_fraction: the fraction of those seeds where ``mode`` is smaller.
    """

    scenario: str
    parameters: str
    mode: str
    baseline: str
    difference: Interval
    better_fraction: float


def _mode_order(mode: str) -> int:
    return CONTROLLER_MODES.index(mode) if mode in CONTROLLER_MODES else len(CONTROLLER_MODES)


def groups(rows: Sequence[Mapping[str, Any]]) -> list[tuple[str, str]]:
    """The (scenario, parameters) groups of the table, in order of appearance."""
    return list(dict.fromkeys((r["scenario"], r.get("parameters") or "{}") for r in rows))


def modes_of(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The modes of the table, in the controller's order (naive, pd, pinv, qp)."""
    return sorted({r["mode"] for r in rows}, key=_mode_order)


def _by_seed(
    rows: Sequence[Mapping[str, Any]], group: tuple[str, str], mode: str, metric: str
) -> dict[int, float]:
    return {
        r["seed"]: float(r[metric])
        for r in rows
        if (r["scenario"], r.get("parameters") or "{}") == group
        and r["mode"] == mode
        and r["status"] == "ok"
        and r.get(metric) is not None
    }


def summarize(rows: Sequence[Mapping[str, Any]], metric: str = "mean_error_m") -> list[ModeSummary]:
    """Every (scenario, parameters, mode) of the table, over its seeds."""
    out = []
    for group in groups(rows):
        for mode in modes_of(rows):
            mine = [
                r
                for r in rows
                if (r["scenario"], r.get("parameters") or "{}") == group and r["mode"] == mode
            ]
            if not mine:
                continue
            values = list(_by_seed(rows, group, mode, metric).values())
            out.append(
                ModeSummary(
                    scenario=group[0],
                    parameters=group[1],
                    mode=mode,
                    value=mean_interval(values),
                    failed=sum(r["status"] != "ok" for r in mine),
                    seeds_identical=len(values) > 1 and len(set(values)) == 1,
                )
            )
    return out


def paired_differences(
    rows: Sequence[Mapping[str, Any]],
    pairs: Sequence[tuple[str, str]] = DEFAULT_PAIRS,
    metric: str = "mean_error_m",
) -> list[PairedDifference]:
    """``mode - baseline`` of ``metric`` seed by seed, for each pair of modes both in
    the table, in each (scenario, parameters) group with a seed both finished."""
    present = set(modes_of(rows))
    out = []
    for mode, baseline in pairs:
        if mode not in present or baseline not in present:
            continue
        for group in groups(rows):
            a = _by_seed(rows, group, mode, metric)
            b = _by_seed(rows, group, baseline, metric)
            seeds = sorted(set(a) & set(b))
            if not seeds:
                continue
            diff = [a[s] - b[s] for s in seeds]
            out.append(
                PairedDifference(
                    scenario=group[0],
                    parameters=group[1],
                    mode=mode,
                    baseline=baseline,
                    difference=mean_interval(diff),
                    better_fraction=sum(d < 0.0 for d in diff) / len(diff),
                )
            )
    return out


def axis_values(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Any]]:
    """Each parameter axis of the table -> its values, in order of appearance."""
    axes: dict[str, list[Any]] = {}
    for row in rows:
        for key, value in json.loads(row.get("parameters") or "{}").items():
            values = axes.setdefault(key, [])
            if value not in values:
                values.append(value)
    return axes
