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

This is the only package of ``allocator`` that may import ``sim`` (lazily, in a command).
"""

from __future__ import annotations

import argparse
import logging
import sys

from allocator.cli import experiments, recording, service
from allocator.errors import DriveError, PcvError, ServiceRunError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pcv", description="pcv-allocator: slip-aware torque "
                                     "allocation for 4-powered-caster vehicles")
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")
    sub = parser.add_subparsers(dest="command", required=True)
    experiments.add_commands(sub)
    service.add_commands(sub)
    recording.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.handler(args)
    except (ServiceRunError, DriveError) as exc:
        print(f"pcv: error: {exc}", file=sys.stderr)
        return 1
    except PcvError as exc:
        print(f"pcv: error: {exc}", file=sys.stderr)
        return 2



if __name__ == "__main__":
    sys.exit(main())
