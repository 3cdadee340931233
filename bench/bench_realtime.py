"""The service in realtime: plant node on the wall clock, allocator node over Zenoh.

::

    python -m bench.bench_realtime [--config configs/paper.toml] [--mode qp]
                                   [--duration 60] [--periods 0.001,0.002]
                                   [--cpus PLANT,ALLOCATOR] [--realtime]
                                   [--spin S] [--burners N]

For each control period in ``--periods`` [s] (the plant's ``control_period`` and the
allocator's dt; physics step unchanged): an allocator node (``pcv serve``'s code)
in a spawned process, the plant node (``pcv plant --clock realtime``'s code) here,
``--duration`` seconds of wall clock. Prints per period length: the fraction of
periods whose command answered the frame just published (it arrived before the
next step), one that answered an older frame (late), none (held), missed deadlines
(a period starting more than one period late), the command age (frames between the
one answered and the one current when applied), and the tracking error from the
plant's truth against the reference at the plant's time. ``--cpus 0,1`` pins the plant
to CPU 0 and the allocator to CPU 1, ``--realtime`` asks both for SCHED_FIFO (``pcv
plant`` / ``pcv serve`` ``--cpu``, ``--realtime``). ``--spin S`` sets both nodes' spin
(``pcv serve`` / ``pcv plant`` ``--spin``; the last column counts the plant's spin
backing off on a contended CPU), ``--burners N`` runs N CPU-bound processes beside
the two nodes for each run (a shared computer; they end with the run). Every session
is loopback-only (``allocator.service.zenoh_config.loopback_config``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import sys
import threading
from pathlib import Path

import numpy as np

from bench.realtime_service import (
    parse_cpus,
    realtime_experiment,
    run_plant_realtime,
    start_allocator,
    stop_process,
)

ROOT = Path(__file__).resolve().parents[1]
__all__ = ["main", "parse_cpus", "run"]  # parse_cpus: bench/bench_zenoh.py takes it from here


def run(
    config: str,
    mode: str,
    duration: float,
    period: float,
    vehicle: str = "rt-1",
    cpus: tuple[int, int] | None = None,
    realtime: bool = False,
    spin: float | None = None,
    burners: int = 0,
) -> dict:
    """One realtime run; the plant's counts plus command ages and tracking error.
    ``cpus``: (plant, allocator) CPUs; the plant's pinning and priority are undone after
    the run. ``spin``: both nodes' ``--spin`` [s] (None: their defaults). ``burners``:
    CPU-bound processes started before the nodes and stopped after the run."""
    from allocator.service.zenoh_config import endpoint, free_port

    experiment = realtime_experiment(config, duration, period)
    steps = round(duration / period)
    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop = context.Event()
    burning = [context.Process(target=_burn, args=(stop,), daemon=True) for _ in range(burners)]
    for burner in burning:
        burner.start()
    process = start_allocator(
        context, config, mode, vehicle, where, period, stop, cpus and cpus[1], realtime, spin=spin
    )
    ages = np.full(steps, -1)
    error = np.full(steps, np.nan)

    def on_step(k: int, command, truth) -> None:
        if command is not None:
            ages[k] = k - command.frame_seq  # frame k was current when applied
        desired = experiment.trajectory.reference((k + 1) * period).pose
        error[k] = np.hypot(*(desired[:2] - truth.pose[:2]))

    try:
        counts, _ = run_plant_realtime(
            experiment,
            where,
            vehicle,
            threading.Event(),
            on_step,
            cpus and cpus[0],
            realtime,
            spin,
        )
    finally:
        stop_process(process, stop)
        for burner in burning:
            stop_process(burner, stop)
    n = counts["periods"]
    applied = ages[:n][ages[:n] >= 0]
    return {
        **counts,
        "age_p50": float(np.median(applied)) if applied.size else np.nan,
        "age_max": int(applied.max()) if applied.size else -1,
        "mean_error_cm": 100 * float(np.nanmean(error[:n])),
        "max_error_cm": 100 * float(np.nanmax(error[:n])),
    }


def _burn(stop) -> None:
    """A CPU-bound process (``--burners``): busy until ``stop`` is set."""
    while not stop.is_set():
        for _ in range(100_000):
            pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    parser.add_argument("--mode", default="qp")
    parser.add_argument("--duration", type=float, default=60.0, help="wall-clock s per run")
    parser.add_argument("--periods", default="0.001,0.002", help="control periods [s]")
    parser.add_argument(
        "--cpus", metavar="PLANT,ALLOCATOR", help="pin the plant and the allocator (e.g. 0,1)"
    )
    parser.add_argument("--realtime", action="store_true", help="ask both for SCHED_FIFO")
    parser.add_argument(
        "--spin", type=float, metavar="S", help="both nodes' --spin [s] (default: theirs)"
    )
    parser.add_argument(
        "--burners", type=int, default=0, metavar="N", help="CPU-bound processes beside them"
    )
    args = parser.parse_args(argv)
    cpus = parse_cpus(parser, args.cpus)
    if not 0 <= args.burners <= 64:
        parser.error(f"--burners {args.burners}: 0 to 64 processes")
    if args.spin is not None and not args.spin >= 0.0:
        parser.error(f"--spin {args.spin:g}: a time in seconds >= 0")
    import importlib.metadata

    print(
        f"# realtime, mode {args.mode}, {args.duration:g} s per run; Zenoh "
        f"{importlib.metadata.version('eclipse-zenoh')}, Python {platform.python_version()}, "
        f"{multiprocessing.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start; "
        f"CPUs (plant, allocator) {cpus or 'not pinned'}, SCHED_FIFO asked: {args.realtime}, "
        f"spin {'default' if args.spin is None else f'{args.spin:g} s'}, "
        f"{args.burners} CPU-bound process(es) beside them"
    )
    print(
        "| rate | periods | on time | late | held | missed deadlines | command age p50 / max "
        "[periods] | mean / max error [cm] | plant spin back-offs |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for period in (float(p) for p in args.periods.split(",")):
        r = run(
            args.config,
            args.mode,
            args.duration,
            period,
            cpus=cpus,
            realtime=args.realtime,
            spin=args.spin,
            burners=args.burners,
        )
        n = max(r["periods"], 1)
        print(
            f"| {1 / period:.0f} Hz | {r['periods']} | {100 * r['on_time'] / n:.1f} % | "
            f"{100 * r['late'] / n:.1f} % | {100 * r['held'] / n:.1f} % | "
            f"{r['missed_deadlines']} | {r['age_p50']:.0f} / {r['age_max']} | "
            f"{r['mean_error_cm']:.2f} / {r['max_error_cm']:.2f} | {r['spin_backoffs']} |",
            flush=True,
        )
    print(f"# load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
