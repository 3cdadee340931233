"""Fuzz the protobuf decoders and the config loaders with a larger budget than the
tests, and count: inputs tried, distinct inputs, accepted, rejected (a typed
error), crashes (anything else, or a broken contract: tests/helpers/fuzz_targets.py).

    python3 -m bench.fuzz [--examples 2000] [--seed N] [--targets decode:trajectory,experiment:full]

Targets: ``decode:<kind>`` for every message kind, ``experiment:paper``,
``experiment:full`` (a file setting every key) and ``vehicle``. Without ``--seed``
the run is derandomized: the same inputs, hence the same figures, every time.
Prints a markdown table (the fuzz rows of docs/reliability.md) and the first
crash of each target; exits 1 if any target crashed.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
import warnings
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import seed as hypothesis_seed

from allocator import wire
from tests.helpers import fuzz_targets as targets

ROOT = Path(__file__).resolve().parents[1]


def target_table(files: targets.LoaderFiles) -> dict:
    """name -> (strategy, target(input) -> "accepted" | "rejected")."""
    table = {
        f"decode:{kind}": (
            targets.payloads(kind),
            lambda raw, k=kind: targets.decode_target(k, raw),
        )
        for kind in wire.KINDS
    }
    table["experiment:paper"] = (
        targets.toml_texts(targets.EXPERIMENT_TEXT),
        lambda raw: targets.experiment_target(files, raw),
    )
    table["experiment:full"] = (
        targets.toml_texts(targets.FULL_EXPERIMENT_TEXT),
        lambda raw: targets.experiment_target(files, raw),
    )
    table["vehicle"] = (
        targets.toml_texts(targets.VEHICLE_TEXT),
        lambda raw: targets.vehicle_target(files, raw),
    )
    return table


def fuzz(strategy, target, examples: int, seed: int | None) -> dict:
    """Run ``target`` on ``examples`` generated inputs; a crash is counted, not raised."""
    counts = {"inputs": 0, "accepted": 0, "rejected": 0, "crashes": 0}
    distinct, crashes = set(), []

    @settings(
        max_examples=examples,
        deadline=None,
        derandomize=seed is None,
        database=None,
        suppress_health_check=list(HealthCheck),
        phases=["generate"],
    )
    @given(raw=strategy)
    def run(raw):
        counts["inputs"] += 1
        distinct.add(hashlib.sha1(raw).digest())
        try:
            counts[target(raw)] += 1
        except Exception as exc:  # a crash: Crash from the contract, or anything else
            counts["crashes"] += 1
            crashes.append((raw, f"{type(exc).__name__}: {exc}"))

    if seed is not None:
        run = hypothesis_seed(seed)(run)
    start = time.perf_counter()
    run()
    counts["distinct"] = len(distinct)
    counts["seconds"] = time.perf_counter() - start
    counts["first_crash"] = crashes[0] if crashes else None
    return counts


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=int, default=2000, help="inputs per target")
    parser.add_argument(
        "--seed", type=int, default=None, help="random seed (default: derandomized)"
    )
    parser.add_argument("--targets", default="", help="comma-separated target names (default: all)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings from extreme values
    files = targets.LoaderFiles()
    try:
        table = target_table(files)
        names = [n for n in args.targets.split(",") if n] or list(table)
        unknown = [n for n in names if n not in table]
        if unknown:
            parser.error(f"unknown targets {unknown}; choose from {', '.join(table)}")
        print(
            f"fuzz: {args.examples} inputs per target, "
            f"{'seed ' + str(args.seed) if args.seed is not None else 'derandomized'}\n"
        )
        print(
            "| target | inputs tried | distinct | accepted | rejected (typed error) | crashes | s |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|")
        total, crashed = {"inputs": 0, "distinct": 0, "crashes": 0}, []
        for name in names:
            result = fuzz(*table[name], args.examples, args.seed)
            print(
                f"| {name} | {result['inputs']} | {result['distinct']} | {result['accepted']} | "
                f"{result['rejected']} | {result['crashes']} | {result['seconds']:.1f} |",
                flush=True,
            )
            for key in total:
                total[key] += result[key]
            if result["first_crash"] is not None:
                crashed.append((name, result["first_crash"]))
        print(f"| **all** | {total['inputs']} | {total['distinct']} | | | {total['crashes']} | |")
        for name, (raw, reason) in crashed:
            print(f"\nfirst crash of {name}: {reason}\n  input: {raw[:400]!r}")
        return 1 if crashed else 0
    finally:
        files.close()


if __name__ == "__main__":
    sys.exit(main())
