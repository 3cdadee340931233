"""``pcv campaign FILE`` and ``pcv campaign report TABLE``: experiment campaigns on Ray
(scenarios x seeds x modes x parameters, :mod:`pcv_sim.campaign`), their Parquet table
and their report (docs/campaigns.md)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from allocator.errors import InputError
from allocator.extras import needs_extra, require_extra

if TYPE_CHECKING:
    from allocator.cli.common import Subparsers

RESULTS = Path("results") / "campaigns"


def _cpus(text: str) -> int:
    """``--cpus N``: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1. Got: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1. Got: {text}")
    return value


def _seconds(text: str) -> float:
    """``--timeout S``: a number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds. Got: {text!r}") from None
    if not 0.0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be > 0 s. Got: {text}")
    return value


def _run_command(args: argparse.Namespace) -> int:
    if args.table is not None:
        raise InputError("TABLE", "only `pcv campaign report TABLE` takes a second argument")
    if args.address not in (None, "local") and args.cpus:
        raise InputError("--cpus", "sets the local Ray's CPUs; a cluster (--address) has its own")
    require_extra("sim", "pcv campaign")
    with needs_extra("campaign", "pcv campaign"):
        import pyarrow  # noqa: F401  (the table; ray is checked once the engine is set up)
    from pcv_sim.campaign.tasks import RayEngine  # (ray itself is imported in engine.start)

    engine = RayEngine(args.address, args.cpus, args.verbose)  # before ray's import: loopback
    address = engine.address
    require_extra("campaign", "pcv campaign")
    require_extra("plot", "pcv campaign")  # the report at the end
    from pcv_sim.campaign.progress import CampaignProgress, format_seconds
    from pcv_sim.campaign.report import summary_markdown, write_report
    from pcv_sim.campaign.spec import load_campaign, runs_left
    from pcv_sim.campaign.table import RunTable

    campaign = load_campaign(args.file)  # every run validated before Ray starts
    out = Path(args.out) if args.out else RESULTS / campaign.name
    table = RunTable(out / "runs")
    done = table.done_ids()
    if done and not args.resume:
        raise InputError(
            "--out",
            f"{table.folder} already holds {len(done)} runs: add --resume to run the rest, "
            "or give another --out",
        )
    todo = runs_left(campaign.runs, done)
    timeout = args.timeout or campaign.timeout
    print(
        f"campaign {campaign.name}: {len(campaign.runs)} runs ({len(campaign.scenarios)} "
        f"scenario(s) x {len(campaign.seeds)} seed(s) x {len(campaign.parameter_sets)} "
        f"parameter set(s) x modes), {len(campaign.runs) - len(todo)} in {table.folder}, "
        f"{len(todo)} to run, timeout {format_seconds(timeout)} per run",
        flush=True,
    )
    if todo:
        with engine:
            where = f"the Ray cluster at {address}" if address else "a local Ray (127.0.0.1)"
            print(f"on {where}: {engine.capacity()} CPU(s)", flush=True)
            progress = CampaignProgress(
                len(campaign.runs), skipped=len(campaign.runs) - len(todo), quiet=args.quiet
            )
            try:
                counts = engine.run(campaign.name, todo, table, timeout, progress)
            finally:
                progress.close()
        print(f"{counts['ok']} finished, {counts['error']} failed, {counts['timeout']} timed out")
    ids = {run.run_id for run in campaign.runs}
    rows = [row for row in table.rows() if row["run_id"] in ids]
    paths = write_report(rows, out)
    print(summary_markdown(rows))
    print(
        f"table {table.folder}/, report {paths[0]}, figures {', '.join(p.name for p in paths[1:])}"
    )
    return 0


def _report_command(args: argparse.Namespace) -> int:
    if args.table is None:
        raise InputError("TABLE", "pcv campaign report needs the table: pcv campaign report TABLE")
    for flag in ("resume", "address", "cpus", "timeout"):
        if getattr(args, flag):
            raise InputError(f"--{flag}", "is for running a campaign, not for its report")
    with needs_extra("campaign", "pcv campaign report"):
        import pyarrow  # noqa: F401
    require_extra("plot", "pcv campaign report")
    from pcv_sim.campaign.report import summary_markdown, write_report
    from pcv_sim.campaign.table import read_rows, table_folder

    folder = table_folder(args.table)
    rows = read_rows(folder)
    if args.out:
        out = Path(args.out)
    elif folder.is_dir():
        out = folder.parent if folder.name == "runs" else folder
    else:
        out = folder.parent
    paths = write_report(rows, out)
    print(summary_markdown(rows))
    print(f"report {paths[0]}, figures {', '.join(p.name for p in paths[1:])}")
    return 0


def _campaign_command(args: argparse.Namespace) -> int:
    return _report_command(args) if args.file == "report" else _run_command(args)


def add_commands(sub: Subparsers) -> None:
    """``campaign`` (and ``campaign report``)."""
    p = sub.add_parser(
        "campaign",
        help="run a campaign (scenarios x seeds x modes x parameters) on Ray, or report a table",
        description="pcv campaign FILE: run every run of a campaign file on Ray (a local "
        "one by default), one Parquet row per run, then its report. "
        "pcv campaign report TABLE: the report of a table again (docs/campaigns.md).",
    )
    p.add_argument(
        "file",
        metavar="FILE",
        help="campaign file, e.g. configs/campaigns/paper-seeds.toml; or `report`",
    )
    p.add_argument(
        "table",
        metavar="TABLE",
        nargs="?",
        help="`report` only: the table (its runs/ folder, its results folder or a .parquet file)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="results folder (default results/campaigns/<name>; report: beside the table)",
    )
    p.add_argument("--resume", action="store_true", help="skip the runs already in the table")
    p.add_argument(
        "--cpus", type=_cpus, metavar="N", help="CPUs of the local Ray (default: the machine's)"
    )
    p.add_argument(
        "--address",
        metavar="ADDR",
        help="run on an existing Ray cluster, e.g. HEAD:6379 "
        "(default: $RAY_ADDRESS, else a local Ray)",
    )
    p.add_argument(
        "--timeout",
        type=_seconds,
        metavar="S",
        help="wall time allowed per run [s] (default: the file's, else 1800)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(handler=_campaign_command)
