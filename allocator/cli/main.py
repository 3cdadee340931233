"""The ``pcv`` command: the parser and the exit codes; each command group is a module
of this package (:mod:`.experiments`, :mod:`.service`, :mod:`.recording`).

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
    pcv campaign FILE [--out DIR] [--resume] [--cpus N] [--address ADDR] [--timeout S]
    pcv campaign report TABLE [--out DIR]

Exit codes: 0 success; a :class:`~allocator.errors.PcvError` ends the command with one
line ``pcv: error: <message>`` on stderr and its class's ``exit_code`` (2 a bad argument
or config, 1 a runtime failure, 3 a node or hub that cannot be reached); 130 when
interrupted (Ctrl-C); argparse's usage errors exit 2 (docs/api.md, "Errors and exit
codes").

This is the only package of ``allocator`` that may import ``pcv_sim`` (lazily, in a command).
"""

from __future__ import annotations

import argparse
import logging
import sys
from importlib.metadata import version

from allocator.cli import campaign, experiments, recording, service
from allocator.errors import EXIT_INTERRUPTED, PcvError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pcv",
        description="pcv-allocator: slip-aware torque allocation for 4-powered-caster vehicles",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")
    parser.add_argument(
        "--version", action="version", version=f"pcv {version('pcv-allocator')}", help="print it"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    experiments.add_commands(sub)
    campaign.add_commands(sub)
    service.add_commands(sub)
    recording.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return args.handler(args)
    except PcvError as exc:
        print(f"pcv: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("pcv: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
