"""``pcv serve``, ``pcv plant``, ``pcv drive`` and ``pcv health`` (docs/service.md)."""

from __future__ import annotations

import json
import logging
from typing import TYPE_CHECKING

from allocator.cli.common import (
    add_zenoh_arguments,
    config_argument,
    duration_seconds,
    session_config,
    stop_on_signals,
)
from allocator.cli.outputs import output_file
from allocator.control.modes import CONTROLLER_MODES
from allocator.extras import require_extra

if TYPE_CHECKING:
    import argparse

    from allocator.cli.common import Subparsers

log = logging.getLogger("pcv")


def _serve_command(args: argparse.Namespace) -> int:
    import threading

    from allocator.service.node import serve, stop_on_signals
    from allocator.service.node_config import load_node_config

    config = load_node_config(args.config, args.vehicle, args.mode)
    zenoh_config = session_config(args)
    stop = threading.Event()
    stop_on_signals(stop)
    serve(config, zenoh_config, stop, cpu=args.cpu, realtime=args.realtime, spin=args.spin)
    return 0


def _plant_command(args: argparse.Namespace) -> int:
    import threading

    require_extra("sim", "pcv plant")
    from pcv_sim.experiment import load_experiment
    from pcv_sim.plant_node import run_plant

    experiment = load_experiment(args.config)
    if args.duration is not None:
        experiment = experiment.with_duration(args.duration)
    zenoh_config = session_config(args, default="connect")
    stop = threading.Event()
    stop_on_signals(stop, "pcv.plant")
    frames = run_plant(
        experiment,
        zenoh_config,
        vehicle_id=args.vehicle,
        stop=stop,
        clock=args.clock,
        cpu=args.cpu,
        realtime=args.realtime,
        spin=args.spin,
    )
    log.info("plant %s: %d frame(s) published", args.vehicle, frames)
    return 0


def _drive_command(args: argparse.Namespace) -> int:
    import threading

    from allocator.service.drive import drive, load_drive_trajectory

    json_file = output_file("--json", args.json, args.force) if args.json else None
    trajectory = load_drive_trajectory(args.config, args.trajectory)
    zenoh_config = session_config(args, default="connect")
    stop = threading.Event()
    stop_on_signals(stop, "pcv.drive")
    summary = drive(
        zenoh_config, args.vehicle, trajectory, stop, args.duration, json_file=json_file
    )
    print(summary.text())
    return 0


def _health_command(args: argparse.Namespace) -> int:
    from allocator.service.health import format_health, query_health

    report = query_health(session_config(args, default="connect"), args.vehicle, args.timeout)
    print(json.dumps(report, indent=2) if args.json else format_health(report))
    return 0


def _spin_seconds(text: str) -> float:
    """``--spin S``: seconds in [0, 1]; a bad value is a usage error (exit 2, one line)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds. Got: {text!r}") from None
    if not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be >= 0 and <= 1 s. Got: {text}")
    return value


def _add_tuning_arguments(p: argparse.ArgumentParser) -> None:
    """``--cpu N`` and ``--realtime`` (:mod:`allocator.service.process_tuning`)."""
    p.add_argument(
        "--cpu",
        type=int,
        metavar="N",
        help="pin the node (and Zenoh's threads) to CPU N; give the plant and the "
        "allocator different ones (docs/performance.md, Realtime)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="ask for SCHED_FIFO priority (needs CAP_SYS_NICE; a warning and ordinary "
        "scheduling otherwise)",
    )


def add_commands(sub: Subparsers) -> None:
    """``serve``, ``plant``, ``drive`` and ``health``."""
    p = sub.add_parser("serve", help="the allocator node over Zenoh (docs/service.md)")
    p.add_argument(
        "config",
        type=config_argument,
        help="experiment file (or a bundled name: paper): vehicle, controller, trajectory, period",
    )
    p.add_argument(
        "--mode",
        choices=[str(mode) for mode in CONTROLLER_MODES],
        help="initial mode (default: the file's first)",
    )
    add_zenoh_arguments(p)
    _add_tuning_arguments(p)
    p.add_argument(
        "--spin",
        type=_spin_seconds,
        metavar="S",
        help="after answering a frame, poll for the next one this long before blocking "
        "(default 0.002; backs off while another process contends for the CPU; 0: block "
        "at once; docs/performance.md)",
    )
    p.set_defaults(handler=_serve_command)
    p = sub.add_parser("plant", help="the DART plant node over Zenoh (docs/service.md)")
    p.add_argument(
        "config", type=config_argument, help="experiment file, or a bundled one by name (paper)"
    )
    p.add_argument(
        "--clock",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="lockstep: wait for the command answering each frame; realtime: "
        "wall-clock rate, last command held",
    )
    p.add_argument("--duration", type=duration_seconds, help="override the simulated time [s]")
    add_zenoh_arguments(p)
    _add_tuning_arguments(p)
    p.add_argument(
        "--spin",
        type=_spin_seconds,
        metavar="S",
        help="wait for a command by polling this long before sleeping between polls "
        "(default 0.002; backs off while another process contends for the CPU; 0: sleep "
        "at once; docs/performance.md)",
    )
    p.set_defaults(handler=_plant_command)
    p = sub.add_parser(
        "drive",
        help="send a trajectory to a running allocator node and stream its state (docs/service.md)",
    )
    p.add_argument(
        "config",
        type=config_argument,
        help="experiment file (or a bundled name: paper) whose [trajectory] is sent",
    )
    p.add_argument(
        "--trajectory",
        metavar="FILE",
        help="a TOML file with a [trajectory] table, sent instead of CONFIG's",
    )
    p.add_argument(
        "--duration", type=duration_seconds, help="stop after S s of wall time (default: at SIGINT)"
    )
    p.add_argument("--json", metavar="FILE", help="write the summary of what was received here")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    add_zenoh_arguments(p)
    p.set_defaults(handler=_drive_command)
    p = sub.add_parser(
        "health",
        help="a running allocator node's counters: rejected inputs by "
        "reason, fallbacks, deadlines, watchdog trips, restarts",
    )
    p.add_argument("--json", action="store_true", help="print the JSON report")
    p.add_argument(
        "--timeout",
        type=duration_seconds,
        default=5.0,
        metavar="S",
        help="wait for an answer [s] (default 5)",
    )
    add_zenoh_arguments(p)
    p.set_defaults(handler=_health_command)
