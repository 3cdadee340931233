"""The ``pcv`` command.

::

    pcv compare CONFIG [--modes naive,pd,pinv,qp] [--out DIR] [--json FILE] [--jobs N]
    pcv run CONFIG --mode MODE [--out DIR] [--json FILE]
    pcv serve CONFIG [--vehicle ID] [--mode MODE] [--listen|--connect tcp/127.0.0.1:PORT]
    pcv plant CONFIG [--vehicle ID] [--duration S] [--listen|--connect tcp/127.0.0.1:PORT]
    pcv drive CONFIG [--vehicle ID] [--connect tcp/127.0.0.1:PORT] [--duration S]
                     [--trajectory FILE] [--json FILE]
    pcv health [--vehicle ID] [--connect tcp/127.0.0.1:PORT] [--json]
    pcv record FILE [--vehicle ID] [--connect tcp/127.0.0.1:PORT] [--config CONFIG]
    pcv replay FILE [--mode MODE | --compare pinv,qp] [--out FILE] [--json FILE]
    pcv plot FILE [--out DIR]

``compare`` runs each mode of an experiment file on the same seed and terrain
(in parallel processes), prints a table, and writes ``metrics.json`` and the
figures into the results folder; ``--transport zenoh`` runs each mode as a plant
node and an allocator node over loopback Zenoh (docs/service.md). ``drive`` sends a
trajectory to a running ``serve`` and streams its state (:mod:`allocator.service.drive`). Exit codes: 0 success, 2 bad config or
arguments, 1 a run failed.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import sys
import time
from pathlib import Path

from allocator.service.drive import DriveError
from allocator.control.controller import CONTROLLER_MODES
from allocator.errors import PcvError

PAPER_MEAN_ERROR_CM = {"common PD (paper)": 19.18, "proposed (paper)": 5.24}
log = logging.getLogger("pcv")

_progress = None  # shared progress array in workers


class ServiceRunError(RuntimeError):
    """A run over Zenoh failed (a node process failed or timed out); exit code 1."""


def _init_worker(progress) -> None:
    global _progress
    _progress = progress


def _run_one(path: str, mode: str, index: int, duration: float | None, record: str | None = None):
    from sim.experiment import load_experiment, run_mode

    experiment = load_experiment(path)
    if duration is not None:
        experiment = _with_duration(experiment, duration)

    def report(fraction: float) -> None:
        if _progress is not None:
            _progress[index] = fraction

    if record is not None:  # --record FILE (allocator/recording/mcap_file.py)
        from allocator.recording.mcap_file import record_run

        record = record_run(experiment, mode, record, report)
    else:
        record = run_mode(experiment, mode, report)
    report(1.0)
    return record


def _with_duration(experiment, duration: float):
    import dataclasses

    return dataclasses.replace(experiment, duration=duration)


def _progress_line(modes, progress, start) -> str:
    parts = [f"{m} {100 * p:5.1f}%" for m, p in zip(modes, progress)]
    return f"\r  {' | '.join(parts)}  [{time.perf_counter() - start:6.1f} s]"


def run_modes(path: str, modes: list[str], jobs: int, duration: float | None, quiet: bool = False,
              record: str | None = None):
    """Run ``modes`` of the experiment at ``path`` in ``jobs`` processes; return records.
    ``record``: an MCAP file per mode (:func:`allocator.recording.mcap_file.mode_path`)."""
    from allocator.recording.mcap_file import mode_path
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
        from sim.figures import write_figures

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
        experiment = _with_duration(experiment, args.duration)
    modes = [args.mode] if args.command == "run" else (args.modes or list(experiment.modes))
    transport = getattr(args, "transport", "inproc")
    if args.record and transport == "zenoh":
        from allocator.recording.mcap_file import RecordingError

        raise RecordingError("--record: in-process runs only; record a Zenoh session with "
                             "`pcv record` (docs/recording.md)")
    start = time.perf_counter()
    if transport == "zenoh":
        from concurrent.futures import ThreadPoolExecutor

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


DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def _session_config(args, default: str = "listen"):
    """The loopback-only Zenoh config of ``--listen`` / ``--connect``; with neither,
    ``default`` ("listen" or "connect") on :data:`DEFAULT_ENDPOINT`."""
    from allocator.service.zenoh_config import loopback_config

    listen, connect = args.listen or [], args.connect or []
    config_file = getattr(args, "zenoh_config", None)
    if not listen and not connect and config_file is None:
        (listen if default == "listen" else connect).append(DEFAULT_ENDPOINT)
    return loopback_config(listen, connect, config_file=config_file,
                           credentials=getattr(args, "zenoh_credentials", None))


def _serve_command(args) -> int:
    import threading

    from allocator.service.node import load_node_config, serve, stop_on_signals

    config = load_node_config(args.config, args.vehicle, args.mode)
    zenoh_config = _session_config(args)
    stop = threading.Event()
    stop_on_signals(stop)
    serve(config, zenoh_config, stop)
    return 0


def _plant_command(args) -> int:
    import threading

    from sim.experiment import load_experiment
    from sim.plant_node import run_plant

    from allocator.service.node import stop_on_signals

    experiment = load_experiment(args.config)
    if args.duration is not None:
        experiment = _with_duration(experiment, args.duration)
    zenoh_config = _session_config(args, default="connect")
    stop = threading.Event()
    stop_on_signals(stop)
    frames = run_plant(experiment, zenoh_config, vehicle_id=args.vehicle, stop=stop,
                       clock=args.clock)
    log.info("plant %s: %d frame(s) published", args.vehicle, frames)
    return 0


def _drive_command(args) -> int:
    import threading

    from allocator.service.drive import drive, load_drive_trajectory
    from allocator.service.node import stop_on_signals

    trajectory = load_drive_trajectory(args.config, args.trajectory)
    zenoh_config = _session_config(args, default="connect")
    stop = threading.Event()
    stop_on_signals(stop)
    summary = drive(zenoh_config, args.vehicle, trajectory, stop, args.duration,
                    json_file=args.json)
    print(summary.text())
    return 0


def _health_command(args) -> int:
    from allocator.service.health import format_health, query_health
    from allocator.service.waits import NodeNotAnswering

    try:
        report = query_health(_session_config(args, default="connect"), args.vehicle,
                              args.timeout)
    except NodeNotAnswering as exc:
        log.error("%s", exc)
        return 1
    print(json.dumps(report, indent=2) if args.json else format_health(report))
    return 0


def _zenoh_allocator_process(path: str, mode: str, vehicle: str, listen: str, stop,
                             level: int) -> None:
    """Child of ``compare --transport zenoh``: the allocator node (session opened here)."""
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    from allocator.service.node import load_node_config, serve
    from allocator.service.zenoh_config import loopback_config

    serve(load_node_config(path, vehicle, mode), loopback_config(listen=[listen]), stop)


def _zenoh_plant_process(path: str, mode: str, duration: float | None, vehicle: str,
                         connect: str, results, level: int) -> None:
    """Child of ``compare --transport zenoh``: the plant node, lockstep, logging the run."""
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    from sim.experiment import load_experiment
    from sim.plant_node import record_lockstep

    from allocator.service.zenoh_config import loopback_config

    try:
        experiment = load_experiment(path)
        if duration is not None:
            experiment = _with_duration(experiment, duration)
        results.put(("ok", record_lockstep(experiment, mode, loopback_config(connect=[connect]),
                                           vehicle)))
    except Exception as exc:  # reported to the parent, which fails the run
        results.put(("error", f"{type(exc).__name__}: {exc}"))


def run_mode_zenoh(path: str, mode: str, duration: float | None, vehicle: str = "pcv-1"):
    """One mode over Zenoh: allocator and plant nodes as spawned processes on a free
    loopback port, lockstep; returns the plant's :class:`~sim.experiment.RunRecord`."""
    import queue

    from allocator.service.zenoh_config import endpoint, free_port

    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop, results = context.Event(), context.Queue()
    level = logging.getLogger().getEffectiveLevel()
    allocator = context.Process(target=_zenoh_allocator_process, name=f"allocator-{mode}",
                                args=(path, mode, vehicle, where, stop, level))
    plant = context.Process(target=_zenoh_plant_process, name=f"plant-{mode}",
                            args=(path, mode, duration, vehicle, where, results, level))
    allocator.start()
    plant.start()
    try:
        while True:
            try:
                status, value = results.get(timeout=1.0)
                break
            except queue.Empty:
                if not plant.is_alive() or not allocator.is_alive():
                    status, value = "error", "a node process exited without a result"
                    break
    finally:
        stop.set()
        for process in (plant, allocator):
            process.join(10.0)
            if process.is_alive():
                log.warning("%s did not stop; terminating it", process.name)
                process.terminate()
                process.join(5.0)
    if status != "ok":
        raise ServiceRunError(f"mode {mode} over zenoh: {value}")
    return value


def _add_zenoh_arguments(p, vehicle: str | None = "pcv-1") -> None:
    p.add_argument("--vehicle", default=vehicle, help="vehicle id: keys under pcv/<vehicle>/"
                   + ("" if vehicle else " (default: the recorded one)"))
    p.add_argument("--listen", action="append", metavar="tcp/127.0.0.1:PORT",
                   help=f"listen endpoint, loopback only (default {DEFAULT_ENDPOINT} "
                   "unless --connect is given)")
    p.add_argument("--connect", action="append", metavar="tcp/127.0.0.1:PORT",
                   help="connect endpoint, loopback only")
    p.add_argument("--zenoh-config", metavar="FILE", help="start from this json5 session config "
                   "(e.g. configs/zenoh/secure/*.json5, docs/security.md); --listen/--connect "
                   "replace its endpoints")
    p.add_argument("--zenoh-credentials", metavar="FILE",
                   help="user/password authentication: a credentials file (docs/security.md)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pcv", description="pcv-allocator: slip-aware torque "
                                     "allocation for 4-powered-caster vehicles")
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in (("compare", "run several modes of an experiment and compare them"),
                            ("run", "run one mode of an experiment")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("config", help="experiment file, e.g. configs/paper.toml")
        if name == "compare":
            p.add_argument("--modes", type=_parse_modes, help="comma-separated, default: the file's modes")
        else:
            p.add_argument("--mode", required=True, choices=CONTROLLER_MODES)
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
    p = sub.add_parser("serve", help="the allocator node over Zenoh (docs/service.md)")
    p.add_argument("config", help="experiment file: vehicle, controller, trajectory, period")
    p.add_argument("--mode", choices=CONTROLLER_MODES, help="initial mode (default: the file's first)")
    _add_zenoh_arguments(p)
    p.set_defaults(handler=_serve_command)
    p = sub.add_parser("plant", help="the DART plant node over Zenoh (docs/service.md)")
    p.add_argument("config", help="experiment file, e.g. configs/paper.toml")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: wait for the command answering each frame; realtime: "
                   "wall-clock rate, last command held")
    p.add_argument("--duration", type=float, help="override the simulated time [s]")
    _add_zenoh_arguments(p)
    p.set_defaults(handler=_plant_command)
    p = sub.add_parser("drive", help="send a trajectory to a running allocator node and stream "
                       "its state (docs/service.md)")
    p.add_argument("config", help="experiment file whose [trajectory] is sent")
    p.add_argument("--trajectory", metavar="FILE",
                   help="a TOML file with a [trajectory] table, sent instead of CONFIG's")
    p.add_argument("--duration", type=float, help="stop after S s of wall time (default: at SIGINT)")
    p.add_argument("--json", metavar="FILE", help="write the summary of what was received here")
    _add_zenoh_arguments(p)
    p.set_defaults(handler=_drive_command)
    p = sub.add_parser("health", help="a running allocator node's counters: rejected inputs by "
                       "reason, fallbacks, deadlines, watchdog trips, restarts")
    p.add_argument("--json", action="store_true", help="print the JSON report")
    p.add_argument("--timeout", type=float, default=5.0, help="wait for an answer [s]")
    _add_zenoh_arguments(p)
    p.set_defaults(handler=_health_command)
    _add_recording_commands(sub)
    return parser


def _add_recording_commands(sub) -> None:
    """``record``, ``replay`` and ``plot`` (docs/recording.md); their code is in
    :mod:`allocator.recording.mcap_file`, :mod:`allocator.recording.replay` and :mod:`allocator.cli.plot`."""
    from allocator.cli.plot import add_plot_arguments
    from allocator.recording.mcap_file import add_record_arguments
    from allocator.recording.replay import add_replay_arguments

    p = sub.add_parser("record", help="record a vehicle's Zenoh messages to an MCAP file")
    add_record_arguments(p)
    _add_zenoh_arguments(p)
    p.set_defaults(handler=_record_command)
    p = sub.add_parser("replay", help="replay a recording's encoder frames through a mode "
                       "offline, or (--to-node) through a running allocator node")
    add_replay_arguments(p)
    p.add_argument("--to-node", action="store_true", help="send the frames and trajectories to "
                   "a running pcv serve (acting as its plant) instead of replaying offline")
    _add_zenoh_arguments(p, vehicle=None)
    p.set_defaults(handler=_replay_command)
    add_plot_arguments(sub.add_parser("plot", help="paper-style figures of a recording (PNG)"))


def _replay_command(args) -> int:
    from allocator.recording.replay import replay_command

    zenoh_config = _session_config(args, default="connect") if args.to_node else None
    return replay_command(args, zenoh_config)


def _record_command(args) -> int:
    from allocator.recording.mcap_file import record_command

    return record_command(args, _session_config(args, default="connect"))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.handler(args)
    except PcvError as exc:
        print(f"pcv: error: {exc}", file=sys.stderr)
        return 2
    except (ServiceRunError, DriveError) as exc:
        print(f"pcv: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
