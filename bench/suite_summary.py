"""Issue 13's figures from a campaign table: qp against pinv, the best mode and the oracle.

::

    python -m bench.suite_summary docs/results/suite

For each scenario of the table (``pcv campaign configs/campaigns/suite.toml``): pinv's,
qp's and the oracle bound's mean tracking error over the seeds with 95 % intervals, the
best of the other modes, qp / pinv, qp − pinv seed by seed with its interval, qp / best
mode and qp / oracle; then the geometric mean of qp / pinv over the scenarios, and the
runs' fallbacks and NaN (docs/results.md, "The scenario suite over five seeds").
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys

from pcv_sim.campaign.stats import paired_differences, summarize
from pcv_sim.campaign.table import read_rows
from pcv_sim.oracle import ORACLE

OTHERS = ("naive", "pd", "pinv")  # the modes qp is compared with (the oracle is a bound)


def cm_interval(interval) -> str:
    """``mean (low-high)`` of an interval in metres, shown in centimetres."""
    return f"{100 * interval.mean:.3g} ({100 * interval.low:.3g}-{100 * interval.high:.3g})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("table", help="a campaign's results folder, its runs/ or a .parquet file")
    args = parser.parse_args(argv)
    try:
        rows = read_rows(args.table)
    except (OSError, ValueError) as exc:
        parser.exit(1, f"suite_summary: {args.table}: {exc}\n")
    means = {(s.scenario, s.mode): s.value for s in summarize(rows)}
    paired = {p.scenario: p.difference for p in paired_differences(rows, [("qp", "pinv")])}
    scenarios = sorted({s for s, _ in means})
    print(
        "| scenario | pinv | qp | oracle (bound) | best other mode | qp / pinv "
        "| qp − pinv, paired 95 % interval [cm] | qp / best | qp / oracle |"
    )
    print("|---|---:|---:|---:|---|---:|---|---:|---:|")
    ratios = []
    for scenario in scenarios:
        qp, pinv, oracle = (means[scenario, m] for m in ("qp", "pinv", ORACLE))
        best = min(OTHERS, key=lambda m: means[scenario, m].mean)
        d = paired[scenario]
        verdict = " (qp better)" if d.high < 0 else " (pinv better)" if d.low > 0 else ""
        ratios.append(qp.mean / pinv.mean)
        print(
            f"| {scenario} | {cm_interval(pinv)} | {cm_interval(qp)} | {100 * oracle.mean:.3g} | {best} "
            f"{100 * means[scenario, best].mean:.3g} | {qp.mean / pinv.mean:.2g} | "
            f"{100 * d.low:+.3g} … {100 * d.high:+.3g}{verdict} | "
            f"{qp.mean / min(qp.mean, means[scenario, best].mean):.2f} | "
            f"{qp.mean / oracle.mean:.1f} |"
        )
    geomean = statistics.geometric_mean(ratios)
    finished = [r for r in rows if r["status"] == "ok"]
    nan = sum(not math.isfinite(r["mean_error_m"]) for r in finished)
    print(
        f"\ngeometric mean of qp / pinv over the {len(ratios)} scenarios: {geomean:.3f}; "
        f"{len(finished)} of {len(rows)} runs finished, fallbacks in all runs: "
        f"{sum(r['fallbacks'] for r in finished)}, runs with NaN: {nan}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
