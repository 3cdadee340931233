"""``pcv record``, ``pcv replay`` and ``pcv plot`` (docs/recording.md).

The recordings (mcap, the ``[record]`` extra) and the figures (matplotlib, ``[plot]``)
are imported by the commands that use them, so that ``pcv`` runs without them.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from allocator.cli.common import (
    add_zenoh_arguments,
    config_argument,
    duration_seconds,
    markdown_table,
    parse_modes,
    session_config,
    stop_on_signals,
)
from allocator.cli.outputs import output_file, output_folder
from allocator.control.modes import CONTROLLER_MODES
from allocator.errors import InputError
from allocator.extras import require_extra

if TYPE_CHECKING:
    import argparse

    import zenoh

    from allocator.cli.common import Subparsers
    from allocator.recording.replay import ReplayResult


def add_commands(sub: Subparsers) -> None:
    """``record``, ``replay`` and ``plot``."""
    p = sub.add_parser("record", help="record a vehicle's Zenoh messages to an MCAP file")
    _add_record_arguments(p)
    add_zenoh_arguments(p)
    p.set_defaults(handler=lambda args: _record(args, session_config(args, default="connect")))
    p = sub.add_parser(
        "replay",
        help="replay a recording's encoder frames through a mode "
        "offline, or (--to-node) through a running allocator node",
    )
    _add_replay_arguments(p)
    p.add_argument(
        "--to-node",
        action="store_true",
        help="send the frames and trajectories to "
        "a running pcv serve (acting as its plant) instead of replaying offline",
    )
    add_zenoh_arguments(p, vehicle=None)
    p.set_defaults(
        handler=lambda args: _replay(
            args, session_config(args, default="connect") if args.to_node else None
        )
    )
    _add_plot_arguments(sub.add_parser("plot", help="paper-style figures of a recording (PNG)"))


def _add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``pcv record`` (the Zenoh ones are added by the CLI)."""
    parser.add_argument("file", help="the MCAP file to write")
    parser.add_argument(
        "--config",
        metavar="CONFIG",
        type=config_argument,
        help="the experiment file the nodes run (or a bundled name), attached so that "
        "`pcv replay` needs nothing else",
    )
    parser.add_argument(
        "--duration",
        type=duration_seconds,
        help="stop after S s of wall time (default: at SIGINT or SIGTERM)",
    )
    parser.add_argument(
        "--compress",
        action="store_true",
        help="zstd chunks: smaller, but a killed recorder loses the open chunk",
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing FILE")


def _record(args: argparse.Namespace, zenoh_config: zenoh.Config) -> int:
    """``pcv record``: record until SIGINT/SIGTERM or ``--duration``; print the counts."""
    require_extra("record", "pcv record")
    from allocator.recording.live import record_zenoh

    path = output_file("FILE", args.file, args.force)
    stop = threading.Event()
    stop_on_signals(stop, "pcv.record")
    writer = record_zenoh(
        path,
        args.vehicle,
        zenoh_config,
        stop,
        args.duration,
        args.config,
        args.compress,
        check_arrivals=True,
    )
    counts = ", ".join(f"{suffix} {n}" for suffix, n in sorted(writer.counts.items()))
    print(f"{args.file}: {counts or 'no messages'}")
    return 0


_REPLAY_COLUMNS = [
    ("mode", "l"),
    ("solver", "l"),
    ("frames", "r"),
    ("frames/s", "r"),
    ("RMS Δτ vs recorded per joint [N m]", "l"),
    ("max abs Δτ [N m]", "r"),
    ("fallbacks", "r"),
    ("solve p50 / p99 [us]", "r"),
]


def replay_table(results: list[ReplayResult]) -> str:
    """A markdown table of replayed modes against the recorded torques."""
    rows = []
    for result in results:
        s = result.summary()
        difference = s["torque_difference_rms_nm"]
        largest = s["torque_difference_max_nm"]
        rows.append(
            [
                result.mode,
                result.solver,
                f"{s['frames']}",
                f"{s['frames_per_s']:.0f}",
                "n/a" if difference is None else " ".join(f"{v:.3g}" for v in difference),
                "n/a" if largest is None else f"{largest:.3g}",
                f"{s['fallbacks']}",
                f"{s['solve_us_p50']:.0f} / {s['solve_us_p99']:.0f}",
            ]
        )
    return markdown_table(_REPLAY_COLUMNS, rows)


def _add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``pcv replay``."""
    parser.add_argument("file", help="a recording (pcv record, pcv run --record)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--mode",
        choices=[str(mode) for mode in CONTROLLER_MODES],
        help="default: the recorded mode",
    )
    which.add_argument("--compare", metavar="MODES", help="comma-separated modes, e.g. pinv,qp")
    parser.add_argument("--solver", help="QP backend (default: the experiment's)")
    parser.add_argument(
        "--config",
        metavar="CONFIG",
        type=config_argument,
        help="experiment file (or a bundled name) to use instead of the attached one",
    )
    parser.add_argument(
        "--out",
        metavar="FILE",
        help="write the recording with the replayed "
        "commands and states beside the recorded ones (MCAP)",
    )
    parser.add_argument("--json", metavar="FILE", help="write the per-mode summary here")
    parser.add_argument(
        "--force", action="store_true", help="overwrite an existing --out or --json file"
    )


def _replay(args: argparse.Namespace, zenoh_config: zenoh.Config | None = None) -> int:
    """``pcv replay``: print the table, write ``--out`` and ``--json``. With
    ``zenoh_config`` (``--to-node``), the running node answers instead
    (:mod:`allocator.recording.replay_to_node`; it runs its own mode: ``--mode``, ``--compare``,
    ``--solver`` and ``--config`` do not apply)."""
    require_extra("record", "pcv replay")
    from allocator.recording.reader import read_recording, recorded_mode
    from allocator.recording.replay import replay, write_replay

    out = output_file("--out", args.out, args.force) if args.out else None
    json_file = output_file("--json", args.json, args.force) if args.json else None
    recording = read_recording(args.file)
    if zenoh_config is not None:
        if args.compare or args.mode or args.solver or args.config:
            raise InputError(
                "--to-node",
                "the node runs its own mode and settings; drop "
                "--mode, --compare, --solver and --config",
            )
        from allocator.recording.replay_to_node import replay_to_node

        results = [replay_to_node(recording, zenoh_config, args.vehicle)]
    else:
        modes = parse_modes(args.compare, "--compare") if args.compare else [args.mode]
        results = [replay(recording, mode, args.solver, args.config) for mode in modes]
    state = (
        "complete" if recording.complete else "cut short" if recording.truncated else "unfinished"
    )
    print(
        f"{args.file}: {len(recording.messages)} message(s), {state}; "
        f"recorded mode {recorded_mode(recording) or 'unknown'}"
    )
    print(replay_table(results))
    if out is not None:
        print(f"wrote {write_replay(recording, results, out)}")
    if json_file is not None:
        json_file.parent.mkdir(parents=True, exist_ok=True)
        json_file.write_text(
            json.dumps(
                {"recording": str(args.file), "modes": {r.mode: r.summary() for r in results}},
                indent=2,
            )
        )
    return 0


def _add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``pcv plot``."""
    parser.add_argument("file", help="a recording (pcv record, pcv run --record)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="folder of the PNGs, new or empty (default: FILE without its suffix)",
    )
    parser.add_argument("--force", action="store_true", help="overwrite the PNGs in the folder")
    parser.set_defaults(handler=_plot_command)


def _plot_command(args: argparse.Namespace) -> int:
    require_extra("record", "pcv plot")
    require_extra("plot", "pcv plot")
    from allocator.cli.plot import plot_recording

    out = args.out if args.out is not None else str(Path(args.file).with_suffix(""))
    paths = plot_recording(args.file, output_folder("--out", out, args.force))
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0
