"""One setting against another in a campaign table, seed by seed, per scenario and mode.

::

    python -m bench.parameter_pairs docs/results/suite-distrust \\
        --axis controller.friction.distrust_below --base 0 --value 0.25

For a campaign whose grid has the axis (``pcv campaign report`` pairs modes within one
setting; this pairs settings within one mode): per scenario and mode, the mean tracking
error E [cm] at ``--base`` and at ``--value`` over the seeds with 95 % intervals, the
paired difference (value − base) with its interval, the seeds on which ``--value`` is
lower, and the geometric mean of the ratios; then, per mode, the geometric mean of the
ratios over the scenarios (docs/results.md quotes it).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict

from bench.suite_summary import cm_interval
from pcv_sim.campaign.stats import mean_interval
from pcv_sim.campaign.table import read_rows


def _setting(text: str) -> float | str:
    """A setting as the table's parameters hold it: a number, else the text."""
    try:
        return float(text)
    except ValueError:
        return text


def _shown(setting: float | str) -> str:
    return f"{setting:g}" if isinstance(setting, float) else setting


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("table", help="a campaign's results folder, its runs/ or a .parquet file")
    parser.add_argument("--axis", required=True, help="the parameter, e.g. controller.x.y")
    parser.add_argument("--base", type=_setting, required=True, help="the setting compared with")
    parser.add_argument("--value", type=_setting, required=True, help="the setting compared")
    args = parser.parse_args(argv)
    try:
        rows = read_rows(args.table)
    except (OSError, ValueError) as exc:
        parser.exit(1, f"parameter_pairs: {args.table}: {exc}\n")
    # (scenario, mode) -> seed -> {setting: E [m]}
    errors: dict[tuple[str, str], dict[int, dict[float | str, float]]] = defaultdict(
        lambda: defaultdict(dict)
    )
    for row in rows:
        setting = json.loads(row["parameters"] or "{}").get(args.axis)
        if row["status"] != "ok" or setting not in (args.base, args.value):
            continue
        errors[row["scenario"], row["mode"]][row["seed"]][setting] = row["mean_error_m"]
    if not errors:
        parser.exit(
            1,
            f"parameter_pairs: no finished run with {args.axis} = {args.base} or "
            f"{args.value} in {args.table}\n",
        )
    base_name, value_name = _shown(args.base), _shown(args.value)
    print(f"# {args.axis}: {value_name} against {base_name}; mean E [cm] (95 % interval)")
    print(f"| scenario | mode | {base_name} | {value_name} | paired | lower on | geo |")
    print("|---|---|---|---|---|---:|---:|")
    per_mode: dict[str, list[float]] = defaultdict(list)
    for (scenario, mode), seeds in sorted(errors.items()):
        both = [s for s in seeds.values() if len(s) == 2]
        if not both:
            continue
        base = mean_interval(s[args.base] for s in both)
        value = mean_interval(s[args.value] for s in both)
        diff = mean_interval(s[args.value] - s[args.base] for s in both)
        lower = sum(s[args.value] < s[args.base] for s in both)
        geo = statistics.geometric_mean(s[args.value] / s[args.base] for s in both)
        per_mode[mode].append(geo)
        print(
            f"| {scenario} | {mode} | {cm_interval(base)} | {cm_interval(value)} | "
            f"{100 * diff.mean:+.3g} ({100 * diff.low:+.3g} … {100 * diff.high:+.3g}) | "
            f"{lower}/{len(both)} | {geo:.2f} |"
        )
    for mode, ratios in sorted(per_mode.items()):
        geo = statistics.geometric_mean(ratios)
        print(f"# {mode}: geometric mean of the ratios over {len(ratios)} scenarios {geo:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
