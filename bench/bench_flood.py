"""A frame flood against the lockstep loop over Zenoh (issue 14, item 2), in one run.

::

    python -m bench.bench_flood [--rate 100000] [--duration 10] [--kinds replay,foreign]
                                [--mode pinv]

For each flood kind (``tests/helpers/flood.py``: ``replay``, one valid frame of the
vehicle replayed; ``foreign``, frames of 1000 other vehicle ids on its key): an
allocator node (``pcv serve``'s code) in a spawned process, the paper's DART plant
here in lockstep against it, and a flooder process publishing ``--rate`` frames/s on
the node's ``encoders`` key for ``--duration`` s, started after 300 periods. Prints
per kind: the rate reached, the plant's round trip (frame published -> the command
answering it dequeued) before and during the flood (p50 / p99 / max; the issue's
target: p99 within 5 ms during the flood), the health queries answered during the
flood (one every 0.2 s) and the slowest answer, the node's RSS growth (target < 50 MB)
and the node's counters. Every session is loopback-only.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys

import numpy as np

from tests.helpers.flood import FLOOD_KINDS, run_flood


def _ms(values: list[float]) -> str:
    if not values:
        return "-"
    v = 1e3 * np.asarray(values)
    return f"{np.percentile(v, 50):.2f} / {np.percentile(v, 99):.2f} / {v.max():.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=100_000.0, help="frames/s")
    parser.add_argument("--duration", type=float, default=10.0, help="flood length [s]")
    parser.add_argument("--kinds", default=",".join(FLOOD_KINDS))
    parser.add_argument("--mode", default="pinv")
    args = parser.parse_args(argv)
    print(
        f"# flood {args.rate:g} frames/s for {args.duration:g} s, lockstep {args.mode}; "
        f"{multiprocessing.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start"
    )
    print(
        "| flood | frames sent (rate) | plant periods | round trip before, p50 / p99 / max "
        "[ms] | during the flood [ms] | health answered (slowest) | node RSS growth | "
        "node counters |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for kind in args.kinds.split(","):
        r = run_flood(kind, args.rate, args.duration, mode=args.mode)
        counts = ", ".join(
            f"{name}: {n}" for name, n in r.counts.items() if name.startswith("encoders")
        )
        slowest = f"{1e3 * max(r.health_latencies):.0f} ms" if r.health_latencies else "-"
        print(
            f"| {kind} | {r.sent} ({r.rate / 1e3:.0f}k/s) | {r.periods} | "
            f"{_ms(r.round_trips['before'])} | {_ms(r.round_trips['during'])} | "
            f"{len(r.health_latencies)} of {r.health_sent} ({slowest}) | "
            f"{r.rss_growth / 1e6:.1f} MB | {counts}"
            + (f"; plant: {r.error}" if r.error else "")
            + " |",
            flush=True,
        )
    print(f"# load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
