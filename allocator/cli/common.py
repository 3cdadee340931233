"""What the ``pcv`` commands share: the loopback Zenoh session flags and the checked
argument types."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeAlias

from allocator.validation import MAX_DURATION

if TYPE_CHECKING:
    from types import FrameType

    import zenoh

    #: what ``add_subparsers()`` returns: each command module's ``add_commands`` takes it
    Subparsers: TypeAlias = argparse._SubParsersAction[argparse.ArgumentParser]

log = logging.getLogger("pcv")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def duration_seconds(text: str) -> float:
    """``--duration S``: a finite number of seconds in (0, :data:`MAX_DURATION`]; a bad
    value is a usage error (exit 2, one line), checked before any work starts."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds. Got: {text!r}") from None
    if not math.isfinite(value) or not 0.0 < value <= MAX_DURATION:
        raise argparse.ArgumentTypeError(f"must be > 0 and <= {MAX_DURATION:g} s. Got: {text}")
    return value


def config_argument(text: str) -> str:
    """``CONFIG``: a path, or the name of a bundled experiment (``paper``;
    :func:`allocator.bundled_configs.resolve_config`)."""
    from pathlib import Path

    from allocator.bundled_configs import bundled_experiments, resolve_config

    resolved, path = resolve_config(text), Path(text)
    if resolved == text and not path.exists() and len(path.parts) == 1 and not path.suffix:
        raise argparse.ArgumentTypeError(  # a name, neither a file nor a bundled experiment
            f"no such file or bundled experiment: {text!r} "
            f"(bundled: {', '.join(bundled_experiments()) or 'none'})"
        )
    return resolved


def positive_int(text: str) -> int:
    """An argument that is a whole number >= 1 (``--jobs N``); else a usage error."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number. Got: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1. Got: {text}")
    return value


def stop_on_signals(stop: threading.Event, logger: str) -> None:
    """Set ``stop`` on SIGINT and SIGTERM (main thread only), logging the signal under
    ``logger``, the command's own (``pcv.plant``, ``pcv.drive``, ``pcv.record``; ``pcv
    serve`` uses :func:`allocator.service.node.stop_on_signals`, under ``pcv.node``)."""

    def handler(signum: int, _frame: FrameType | None) -> None:
        logging.getLogger(logger).info("%s: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def session_config(args: argparse.Namespace, default: str = "listen") -> zenoh.Config:
    """The loopback-only Zenoh config of ``--listen`` / ``--connect``; with neither,
    ``default`` ("listen" or "connect") on :data:`DEFAULT_ENDPOINT`."""
    from allocator.service.zenoh_config import loopback_config

    listen, connect = args.listen or [], args.connect or []
    config_file = getattr(args, "zenoh_config", None)
    if not listen and not connect and config_file is None:
        (listen if default == "listen" else connect).append(DEFAULT_ENDPOINT)
    return loopback_config(
        listen,
        connect,
        config_file=config_file,
        credentials=getattr(args, "zenoh_credentials", None),
    )


def add_zenoh_arguments(p: argparse.ArgumentParser, vehicle: str | None = "pcv-1") -> None:
    p.add_argument(
        "--vehicle",
        default=vehicle,
        help="vehicle id: keys under pcv/<vehicle>/"
        + ("" if vehicle else " (default: the recorded one)"),
    )
    p.add_argument(
        "--listen",
        action="append",
        metavar="tcp/127.0.0.1:PORT",
        help=f"listen endpoint, loopback only (default {DEFAULT_ENDPOINT} "
        "unless --connect is given)",
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="tcp/127.0.0.1:PORT",
        help="connect endpoint, loopback only",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="start from this json5 session config "
        "(e.g. configs/zenoh/secure/*.json5, docs/security.md); --listen/--connect "
        "replace its endpoints",
    )
    p.add_argument(
        "--zenoh-credentials",
        metavar="FILE",
        help="user/password authentication: a credentials file (docs/security.md)",
    )


def parse_modes(text: str, option: str, simulation: bool = False) -> list[str]:
    """The controller modes of a comma-separated list (``--modes``, ``--compare``);
    with ``simulation``, also the simulation-only ``oracle`` (:mod:`sim.oracle`).

    Raises:
        UnknownModeError: an unknown mode, or none; ``"<option>: unknown mode(s) ..."``;
            a mode given twice, ``"<option>: mode(s) given twice: ..."``.
    """
    from allocator.control.modes import CONTROLLER_MODES
    from allocator.errors import UnknownModeError

    known: tuple[str, ...] = tuple(CONTROLLER_MODES)
    if simulation:
        from sim.oracle import SIM_MODES

        known = SIM_MODES
    modes = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in modes if m not in known]
    if bad or not modes:
        raise UnknownModeError(
            f"{option}: unknown mode(s) {', '.join(bad) or '(none)'}; "
            f"choose from {', '.join(known)}"
        )
    twice = sorted({m for m in modes if modes.count(m) > 1})
    if twice:
        raise UnknownModeError(f"{option}: mode(s) given twice: {', '.join(twice)}")
    return modes


def modes_argument(option: str, simulation: bool = False) -> Callable[[str], list[str]]:
    """:func:`parse_modes` as an argparse ``type`` (a bad list is a usage error)."""
    from allocator.errors import UnknownModeError

    def parse(text: str) -> list[str]:
        try:
            return parse_modes(text, option, simulation)
        except UnknownModeError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{option}: ")) from None

    return parse


def markdown_table(columns: list[tuple[str, str]], rows: list[list[str]]) -> str:
    """A markdown table: ``columns`` as (title, alignment: "l" or "r"), then the
    rows of cell texts (a row may be shorter: the rest is left empty)."""
    lines = [
        "| " + " | ".join(title for title, _ in columns) + " |",
        "|" + "|".join("---:" if align == "r" else "---" for _, align in columns) + "|",
    ]
    for row in rows:
        cells = list(row) + [""] * (len(columns) - len(row))
        lines.append("|" + "|".join(f" {cell} " if cell else " " for cell in cells) + "|")
    return "\n".join(lines)
