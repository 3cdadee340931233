"""``pcv compare`` and ``pcv run``: modes of an experiment in parallel processes (or over
Zenoh), a table, ``metrics.json`` and the figures."""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import sys
import time
from pathlib import Path

from allocator.control.modes import CONTROLLER_MODES

log = logging.getLogger("pcv")

PAPER_MEAN_ERROR_CM = {"common PD (paper)": 19.18, "proposed (paper)": 5.24}

_progress = None  # shared progress array in workers



def _init_worker(progress) -> None:
    global _progress
    _progress = progress



def _run_one(path: str, mode: str, index: int, duration: float | None, record: str | None = None):
    from sim.experiment import load_experiment, run_mode

    experiment = load_experiment(path)
    if duration is not None:
        experiment = experiment.with_duration(duration)

    def report(fraction: float) -> None:
        if _progress is not None:
            _progress[index] = fraction

    if record is not None:  # --record FILE (allocator/recording/mcap_file.py)
        from sim.experiment import record_run

        record = record_run(experiment, mode, record, report)
    else:
        record = run_mode(experiment, mode, report)
    report(1.0)
    return record



def _progress_line(modes, progress, start) -> str:
    parts = [f"{m} {100 * p:5.1f}%" for m, p in zip(modes, progress)]
    return f"\r  {' | '.join(parts)}  [{time.perf_counter() - start:6.1f} s]"



def run_modes(path: str, modes: list[str], jobs: int, duration: float | None, quiet: bool = False,
              record: str | None = None):
    """Run ``modes`` of the experiment at ``path`` in ``jobs`` processes; return records.
    ``record``: an MCAP file per mode (:func:`allocator.recording.mcap_file.mode_path`)."""
    from allocator.recording.run_recorder import mode_path
    context = multiprocessing.get_context("spawn")
    progress = context.Array("d", len(modes), lock=False)
    start = time.perf_counter()
    live = not quiet and sys.stderr.isatty()  # a redrawn bar on a terminal, else a line per 10 s
    last_line = start
    with context.Pool(jobs, initializer=_init_worker, initargs=(progress,)) as pool:
        pending = [pool.apply_async(_run_one, (path, mode, i, duration, record and str(
            mode_path(record, mode, modes)))) for i, mode in enumerate(modes)]
        while not all(p.ready() for p in pending):
            time.sleep(0.5)
            if live:
                sys.stderr.write(_progress_line(modes, progress, start))
                sys.stderr.flush()
            elif not quiet and time.perf_counter() - last_line >= 10.0:
                last_line = time.perf_counter()
                sys.stderr.write(_progress_line(modes, progress, start).lstrip("\r") + "\n")
        records = [p.get() for p in pending]
    if live:
        sys.stderr.write(_progress_line(modes, [1.0] * len(modes), start) + "\n")
    return records



def format_table(records) -> str:
    lines = ["| mode | mean E [cm] | RMS E [cm] | max E [cm] | final E [cm] | wheel 1 mean abs slip (roll, steer) "
             "| wheel 1 contact slip [mm/s] | alloc p50 / p99 [us] | fallbacks | wall [s] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for rec in records:
        m = rec.metrics()
        lines.append(
            f"| {rec.mode} | {100 * m['mean_error_m']:.2f} | {100 * m['rms_error_m']:.2f} | "
            f"{100 * m['max_error_m']:.2f} | {100 * m['final_error_m']:.2f} | "
            f"{m['mean_abs_slip'][0]:.3f}, {m['mean_abs_slip'][1]:.3f} | "
            f"{1000 * m['mean_contact_slip_mps'][0]:.1f} | "
            f"{m['solve_us_p50']:.0f} / {m['solve_us_p99']:.0f} | {m['fallbacks']} | {m['wall_s']:.1f} |")
    lines += [f"| {name} | {value:.2f} | | | | | | | | |" for name, value in PAPER_MEAN_ERROR_CM.items()]
    return "\n".join(lines)



def _write_outputs(experiment, records, out: Path | None, json_file: Path | None, wall: float,
                   transport: str = "inproc") -> None:
    payload = {"config": experiment.path, "transport": transport, "duration_s": experiment.duration,
               "seed": experiment.seed, "wall_s": wall,
               "modes": {rec.mode: rec.metrics() for rec in records}}
    if out is not None:
        from allocator.plot.figures import write_figures

        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(payload, indent=2))
        (out / "table.md").write_text(format_table(records) + "\n")
        for path in write_figures(records, out, experiment.name):
            log.info("wrote %s", path)
        print(f"results in {out}/ (metrics.json, table.md, path.png, slip.png, error.png)")
    if json_file is not None:
        json_file.parent.mkdir(parents=True, exist_ok=True)
        json_file.write_text(json.dumps(payload, indent=2))



def _parse_modes(text: str) -> list[str]:
    modes = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in modes if m not in CONTROLLER_MODES]
    if bad or not modes:
        raise argparse.ArgumentTypeError(
            f"unknown mode(s) {', '.join(bad) or '(none)'}; choose from {', '.join(CONTROLLER_MODES)}")
    return modes



def _experiment_command(args) -> int:
    from sim.experiment import load_experiment

    experiment = load_experiment(args.config)  # validate before forking workers
    if args.duration is not None:
        experiment = experiment.with_duration(args.duration)
    modes = [args.mode] if args.command == "run" else (args.modes or list(experiment.modes))
    transport = getattr(args, "transport", "inproc")
    if args.record and transport == "zenoh":
        from allocator.recording.writer import RecordingError

        raise RecordingError("--record: in-process runs only; record a Zenoh session with "
                             "`pcv record` (docs/recording.md)")
    start = time.perf_counter()
    if transport == "zenoh":
        from concurrent.futures import ThreadPoolExecutor

        from sim.zenoh_run import run_mode_zenoh

        jobs = args.jobs or 1
        print(f"{experiment.name}: {experiment.duration:g} s simulated, modes {', '.join(modes)}, "
              f"seed {experiment.seed}, over zenoh (lockstep, {jobs} mode(s) at a time)")
        with ThreadPoolExecutor(jobs) as pool:  # each mode: its own vehicle id, nodes, port
            records = list(pool.map(lambda mode: run_mode_zenoh(
                args.config, mode, args.duration, f"pcv-{mode}"), modes))
    else:
        jobs = args.jobs or min(len(modes), os.cpu_count() or 1)
        print(f"{experiment.name}: {experiment.duration:g} s simulated, modes {', '.join(modes)}, "
              f"seed {experiment.seed}, {jobs} process(es)")
        records = run_modes(args.config, modes, jobs, args.duration, args.quiet, args.record)
    wall = time.perf_counter() - start
    print(format_table(records))
    print(f"wall time {wall:.1f} s")
    out = Path(args.out) if args.out else Path("results") / experiment.name
    _write_outputs(experiment, records, out, Path(args.json) if args.json else None, wall,
                   transport)
    return 0



def add_commands(sub) -> None:
    """``compare`` and ``run``."""
    for name, help_text in (("compare", "run several modes of an experiment and compare them"),
                            ("run", "run one mode of an experiment")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("config", help="experiment file, e.g. configs/paper.toml")
        if name == "compare":
            p.add_argument("--modes", type=_parse_modes, help="comma-separated, default: the file's modes")
        else:
            p.add_argument("--mode", required=True,
                           choices=[str(mode) for mode in CONTROLLER_MODES])
        p.add_argument("--out", help="results folder (default results/<name>)")
        p.add_argument("--json", help="also write the metrics JSON here")
        p.add_argument("--jobs", type=int, help="parallel processes (default: one per mode, up to the cores)")
        p.add_argument("--duration", type=float, help="override the simulated time [s]")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.add_argument("--record", metavar="FILE", help="record each run to an MCAP file "
                       "(compare: FILE-<mode>.mcap per mode; docs/recording.md)")
        if name == "compare":
            p.add_argument("--transport", choices=("inproc", "zenoh"), default="inproc",
                           help="inproc: one process per mode; zenoh: plant and allocator nodes "
                           "as separate processes over loopback Zenoh, lockstep")
        p.set_defaults(handler=_experiment_command)

