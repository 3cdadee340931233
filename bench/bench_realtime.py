"""The service in realtime: plant node on the wall clock, allocator node over Zenoh.

::

    python -m bench.bench_realtime [--config configs/paper.toml] [--mode qp]
                                   [--duration 60] [--periods 0.001,0.002]
                                   [--cpus PLANT,ALLOCATOR] [--realtime]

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
plant`` / ``pcv serve`` ``--cpu``, ``--realtime``). Every session is loopback-only
(``allocator.service.zenoh_config.loopback_config``).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import multiprocessing
import os
import platform
import sys
import threading
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _allocator(
    path: str,
    mode: str,
    vehicle: str,
    listen: str,
    period: float,
    stop,
    cpu: int | None = None,
    realtime: bool = False,
) -> None:
    """The allocator node of ``path`` with its control period set to ``period`` [s]."""
    logging.basicConfig(level=logging.WARNING)
    from allocator.service.node import serve
    from allocator.service.node_config import load_node_config
    from allocator.service.zenoh_config import loopback_config

    config = dataclasses.replace(load_node_config(path, vehicle, mode), period=period)
    serve(config, loopback_config(listen=[listen]), stop, cpu=cpu, realtime=realtime)


def run(
    config: str,
    mode: str,
    duration: float,
    period: float,
    vehicle: str = "rt-1",
    cpus: tuple[int, int] | None = None,
    realtime: bool = False,
) -> dict:
    """One realtime run; the plant's counts plus command ages and tracking error.
    ``cpus``: (plant, allocator) CPUs; the plant's pinning and priority are undone after
    the run."""
    import zenoh

    from allocator.service.process_tuning import freeze_gc, tune_process
    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from sim.experiment import load_experiment
    from sim.plant_node import PlantNode

    experiment = load_experiment(config)
    steps = round(duration / period)
    experiment = dataclasses.replace(
        experiment,
        duration=duration,
        plant_config=dataclasses.replace(experiment.plant_config, control_period=period),
    )
    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop = context.Event()
    process = context.Process(
        target=_allocator,
        name="allocator",
        args=(config, mode, vehicle, where, period, stop, cpus and cpus[1], realtime),
    )
    process.start()
    ages = np.full(steps, -1)
    error = np.full(steps, np.nan)
    affinity, policy = os.sched_getaffinity(0), os.sched_getscheduler(0)
    try:
        tune_process(cpus and cpus[0], realtime)
        with zenoh.open(loopback_config(connect=[where])) as session:
            node = PlantNode(session, experiment, vehicle)
            freeze_gc()

            def on_step(k: int, command, truth) -> None:
                if command is not None:
                    ages[k] = k - command.frame_seq  # frame k was current when applied
                desired = experiment.trajectory.reference((k + 1) * period).pose
                error[k] = np.hypot(*(desired[:2] - truth.pose[:2]))

            try:
                counts = node.run_realtime(steps, threading.Event(), on_step)
            finally:
                node.close()
    finally:
        os.sched_setaffinity(0, affinity)
        if os.sched_getscheduler(0) != policy:
            os.sched_setscheduler(0, policy, os.sched_param(0))
        gc.unfreeze()
        stop.set()
        process.join(10.0)
        if process.is_alive():
            process.terminate()
            process.join(5.0)
    n = counts["periods"]
    applied = ages[:n][ages[:n] >= 0]
    return {
        **counts,
        "age_p50": float(np.median(applied)) if applied.size else np.nan,
        "age_max": int(applied.max()) if applied.size else -1,
        "mean_error_cm": 100 * float(np.nanmean(error[:n])),
        "max_error_cm": 100 * float(np.nanmax(error[:n])),
    }


def parse_cpus(parser: argparse.ArgumentParser, text: str | None) -> tuple[int, int] | None:
    """``--cpus PLANT,ALLOCATOR`` as two CPU numbers (None if not given)."""
    if text is None:
        return None
    try:
        plant, allocator = (int(c) for c in text.split(","))
    except ValueError:
        parser.error(f"--cpus {text}: two CPU numbers, PLANT,ALLOCATOR (e.g. 0,1)")
    return plant, allocator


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
    args = parser.parse_args(argv)
    cpus = parse_cpus(parser, args.cpus)
    import importlib.metadata

    print(
        f"# realtime, mode {args.mode}, {args.duration:g} s per run; Zenoh "
        f"{importlib.metadata.version('eclipse-zenoh')}, Python {platform.python_version()}, "
        f"{multiprocessing.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start; "
        f"CPUs (plant, allocator) {cpus or 'not pinned'}, SCHED_FIFO asked: {args.realtime}"
    )
    print(
        "| rate | periods | on time | late | held | missed deadlines | command age p50 / max "
        "[periods] | mean / max error [cm] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for period in (float(p) for p in args.periods.split(",")):
        r = run(args.config, args.mode, args.duration, period, cpus=cpus, realtime=args.realtime)
        n = max(r["periods"], 1)
        print(
            f"| {1 / period:.0f} Hz | {r['periods']} | {100 * r['on_time'] / n:.1f} % | "
            f"{100 * r['late'] / n:.1f} % | {100 * r['held'] / n:.1f} % | "
            f"{r['missed_deadlines']} | {r['age_p50']:.0f} / {r['age_max']} | "
            f"{r['mean_error_cm']:.2f} / {r['max_error_cm']:.2f} |",
            flush=True,
        )
    print(f"# load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
