"""``pcv compare`` and ``pcv run``: modes of an experiment in parallel processes (or over
Zenoh), a table, ``metrics.json`` and the figures."""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import multiprocessing.connection
import os
import pickle
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import TYPE_CHECKING, Any

from allocator.cli.common import (
    config_argument,
    duration_seconds,
    markdown_table,
    modes_argument,
    positive_int,
)
from allocator.cli.outputs import new_results_folder, output_file, output_folder, results_base
from allocator.control.modes import CONTROLLER_MODES
from allocator.errors import InputError, WorkerError
from allocator.extras import require_extra
from allocator.validation import MAX_DURATION

if TYPE_CHECKING:
    from allocator.cli.common import Subparsers
    from allocator.evaluation.run_record import RunRecord
    from sim.experiment import Experiment

log = logging.getLogger("pcv")

#: the paper's mean E(t) (Liu, Jia, Xi, section V: figs. 5 and 6, 100 s)
PAPER_MEAN_ERROR_CM = {"paper: common PD (fig. 5)": 19.18, "paper: proposed (fig. 6)": 5.24}
#: the experiments that are the paper's scenario (their results sit beside the paper's)
PAPER_SCENARIOS = ("paper", "paper-per-frame")
PAPER_DURATION = 100.0  #: [s] the paper's run: 50 s at 0.2 m/s, then 50 s at 0.15 m/s

MODES_LEGEND = (
    "modes: naive = odometry over all 8 encoders + pseudo-inverse; "
    "pd = the paper's subset estimator (eq. 18) + pseudo-inverse; "
    "pinv = subset estimator + pseudo-inverse + null-space slip term (eq. 25, the paper's "
    "method); qp = subset estimator + slip-weighted QP with friction pyramids (ours); "
    "all with the same computed-torque PD law (eq. 21-22)"
)
#: the legend line of the simulation-only oracle (:mod:`sim.oracle`), when it ran
ORACLE_LEGEND = (
    "oracle (bound) = the qp mode's law and QP fed the plant's true pose, twist, slip "
    "and per-wheel mu (simulation only): the bound no encoder-only mode can beat, "
    "not a product mode"
)
WHEELS_LEGEND = (
    "wheel k: the estimator's mean abs slip ratio of roll_k and steer_k [-]; the true "
    "mean contact slip speed of wheel k [mm/s]; slip excited: the periods in which some "
    "wheel's true contact slip exceeds 1 cm/s [%]"
)
PAPER_NOTE = (
    "paper: the mean E(t) of Liu, Jia and Xi (their plant and terrain, 100 s). Their "
    '"common PD" is the PD law without their estimator and torque distribution, '
    "closest to our naive; our pd already feeds back the subset estimator, so it is not "
    "the paper's common PD"
)

_progress: Any = None  # shared progress array in workers (a multiprocessing Array)


def _run_one(
    path: str, mode: str, index: int, duration: float | None, record: str | None = None
) -> RunRecord:
    from sim.experiment import load_experiment, run_mode

    experiment = load_experiment(path)
    if duration is not None:
        experiment = experiment.with_duration(duration)

    def report(fraction: float) -> None:
        if _progress is not None:
            _progress[index] = fraction

    if record is not None:  # --record FILE (allocator/recording/run_recorder.py)
        from sim.experiment import record_run

        result = record_run(experiment, mode, record, report)
    else:
        result = run_mode(experiment, mode, report)
    report(1.0)
    return result


def _progress_line(modes: Sequence[str], progress: Sequence[float], start: float) -> str:
    parts = [f"{m} {100 * p:5.1f}%" for m, p in zip(modes, progress, strict=False)]
    return f"\r  {' | '.join(parts)}  [{time.perf_counter() - start:6.1f} s]"


def _worker(
    sender: Connection, progress: Any, run_one: Callable[..., RunRecord], task: tuple[Any, ...]
) -> None:
    """A spawned worker of :func:`run_modes`: ``run_one(*task)``, its result or its error
    sent to the parent as ``("ok", record)`` or ``("error", exception)``."""
    global _progress
    _progress = progress
    result: tuple[str, Any]
    try:
        result = ("ok", run_one(*task))
    except BaseException as exc:
        exc.add_note("in the worker:\n" + "".join(traceback.format_exception(exc)).rstrip())
        result = ("error", _portable(exc))
    try:
        sender.send(result)
    except Exception as exc:
        sender.send(
            ("error", WorkerError(f"the result does not pickle: {type(exc).__name__}: {exc}"))
        )
    sender.close()


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a :class:`WorkerError` naming it: an error
    that fails to unpickle in the parent must not take the run down with it."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:
        return WorkerError(f"{type(exc).__name__}: {exc}")
    return exc


def _received(mode: str, process: BaseProcess, receiver: Connection) -> RunRecord:
    """The record of the worker running ``mode``, once ``receiver`` is readable; its
    error raised here.

    Raises:
        WorkerError: the worker ended without a result (killed, crashed) or sent one
            that cannot be read.
    """
    try:
        status, value = receiver.recv()
    except EOFError:
        process.join()
        raise WorkerError(
            f"mode {mode}: the worker process ended without a result "
            f"({_how_it_ended(process.exitcode)})"
        ) from None
    except Exception as exc:
        raise WorkerError(
            f"mode {mode}: the worker's result cannot be read: {type(exc).__name__}: {exc}"
        ) from None
    finally:
        receiver.close()
    process.join()
    if status == "error":
        raise value
    return value


def _how_it_ended(exitcode: int | None) -> str:
    """``killed by SIGKILL`` for a negative exit code of a signal, else ``exit code N``."""
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            pass
    return f"exit code {exitcode}"


def run_modes(
    path: str,
    modes: list[str],
    jobs: int,
    duration: float | None,
    quiet: bool = False,
    record: str | None = None,
    run_one: Callable[..., RunRecord] = _run_one,
) -> list[RunRecord]:
    """Run ``modes`` of the experiment at ``path`` in up to ``jobs`` spawned processes (one
    per mode); return their records, in the order of ``modes``.

    A worker's error is raised here as it was raised in the worker (a
    :class:`~allocator.errors.PcvError` keeps its exit code); the other workers are then
    stopped. Nothing waits on a worker that died: its end is seen at once.

    Args:
        record: an MCAP file per mode (:func:`allocator.recording.run_recorder.mode_path`).
        run_one: what a worker runs, ``run_one(path, mode, index, duration, record)``
            returning the mode's record (default: the experiment); a module-level
            function, as the workers import it by name.

    Raises:
        InputError: ``jobs`` < 1.
        WorkerError: a worker ended without a result (killed, crashed).
    """
    if record is not None:  # the recordings need the [record] extra, a plain run does not
        from allocator.recording.run_recorder import mode_path

    if jobs < 1:
        raise InputError("jobs", f"must be at least 1, got {jobs}")
    context = multiprocessing.get_context("spawn")
    progress = context.Array("d", len(modes), lock=False)
    start = time.perf_counter()
    live = not quiet and sys.stderr.isatty()  # a redrawn bar on a terminal, else a line per 10 s
    last_line = start
    waiting = [
        (i, (path, mode, i, duration, record and str(mode_path(record, mode, modes))))
        for i, mode in enumerate(modes)
    ]
    # mode index -> (process, receiving end of its pipe)
    running: dict[int, tuple[BaseProcess, Connection]] = {}
    records: list[Any] = [None] * len(modes)
    try:
        while waiting or running:
            while waiting and len(running) < jobs:
                index, task = waiting.pop(0)
                receiver, sender = context.Pipe(duplex=False)
                process = context.Process(
                    target=_worker,
                    args=(sender, progress, run_one, task),
                    name=f"pcv-{modes[index]}",
                    daemon=True,
                )
                process.start()
                sender.close()  # the worker's end: its exit reads as EOF here
                running[index] = (process, receiver)
            ready = multiprocessing.connection.wait([r for _, r in running.values()], timeout=0.5)
            for index in [i for i, (_, r) in running.items() if r in ready]:
                records[index] = _received(modes[index], *running.pop(index))
            if live:
                sys.stderr.write(_progress_line(modes, progress, start))
                sys.stderr.flush()
            elif not quiet and time.perf_counter() - last_line >= 10.0:
                last_line = time.perf_counter()
                sys.stderr.write(_progress_line(modes, progress, start).lstrip("\r") + "\n")
    except BaseException:
        if live:
            sys.stderr.write("\n")  # the error's line below the bar, not over it
        raise
    finally:
        for worker, receiving in running.values():  # after an error: stop the others
            worker.terminate()
            worker.join()
            receiving.close()
    if live:
        sys.stderr.write(_progress_line(modes, [1.0] * len(modes), start) + "\n")
    return records


_COMPARE_COLUMNS = [
    ("mode", "l"),
    ("mean E [cm]", "r"),
    ("RMS E [cm]", "r"),
    ("max E [cm]", "r"),
    ("final E [cm]", "r"),
    *[(f"wheel {wheel}", "r") for wheel in range(1, 5)],
    ("slip excited [%]", "r"),
    ("alloc p50 / p99 [us]", "r"),
    ("fallbacks", "r"),
    ("wall [s]", "r"),
]


def shows_paper_figures(experiment: Experiment) -> bool:
    """Whether the table shows the paper's figures: only for the paper's scenario
    (:data:`PAPER_SCENARIOS`) run for the paper's :data:`PAPER_DURATION`."""
    return experiment.name in PAPER_SCENARIOS and experiment.duration == PAPER_DURATION


def _wheel_cell(wheel: dict[str, Any]) -> str:
    """A wheel's cell of the table (:data:`WHEELS_LEGEND`): ``roll, steer; contact``
    (mean |s| [-]; true mean contact slip speed [mm/s], ``-`` without truth)."""
    contact = wheel["mean_contact_slip_mps"]
    speed = "-" if contact is None else f"{1000 * contact:.1f}"
    return f"{wheel['mean_abs_slip_roll']:.3f}, {wheel['mean_abs_slip_steer']:.3f}; {speed}"


def _percent(fraction: float | None) -> str:
    """A fraction [-] as a percentage cell, ``-`` when unknown (no truth)."""
    return "-" if fraction is None else f"{100 * fraction:.1f}"


def format_table(records: Sequence[RunRecord], paper: bool = False) -> str:
    """The markdown table of ``pcv compare``: the metrics of each run record
    (:meth:`allocator.evaluation.run_record.RunRecord.metrics`), every wheel's slip in
    its own column (a slip of wheel 3 shows in wheel 3's), with ``paper`` the
    paper's values as rows labelled ``paper: ...``; then the legend of the wheel
    columns and of the modes (and with ``paper``, how the paper's rows differ from
    ours)."""
    from sim.oracle import ORACLE, ORACLE_LABEL

    rows = []
    for rec in records:
        m = rec.metrics()
        rows.append(
            [
                ORACLE_LABEL if rec.mode == ORACLE else rec.mode,
                f"{100 * m['mean_error_m']:.2f}",
                f"{100 * m['rms_error_m']:.2f}",
                f"{100 * m['max_error_m']:.2f}",
                f"{100 * m['final_error_m']:.2f}",
                *[_wheel_cell(wheel) for wheel in m["wheels"].values()],
                _percent(m["slip_excited_fraction"]),
                f"{m['solve_us_p50']:.0f} / {m['solve_us_p99']:.0f}",
                f"{m['fallbacks']}",
                f"{m['wall_s']:.1f}",
            ]
        )
    if paper:
        rows += [[name, f"{value:.2f}"] for name, value in PAPER_MEAN_ERROR_CM.items()]
    notes = [WHEELS_LEGEND, MODES_LEGEND]
    notes += [ORACLE_LEGEND] if any(rec.mode == ORACLE for rec in records) else []
    notes += [PAPER_NOTE] if paper else []
    return markdown_table(_COMPARE_COLUMNS, rows) + "\n\n" + "\n\n".join(notes)


def _write_outputs(
    experiment: Experiment,
    records: list[RunRecord],
    out: Path | None,
    json_file: Path | None,
    wall: float,
    transport: str = "inproc",
) -> None:
    payload = {
        "config": experiment.path,
        "transport": transport,
        "duration_s": experiment.duration,
        "seed": experiment.seed,
        "wall_s": wall,
        "modes": {rec.mode: rec.metrics() for rec in records},
    }
    if out is not None:
        from allocator.plot.figures import write_figures

        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(payload, indent=2))
        table = format_table(records, shows_paper_figures(experiment))
        (out / "table.md").write_text(table + "\n")
        slip_max = experiment.settings.estimator.slip_max
        for path in write_figures(records, out, experiment.name, slip_max):
            log.info("wrote %s", path)
        print(f"results in {out}/ (metrics.json, table.md, path.png, slip.png, error.png)")
    if json_file is not None:
        json_file.parent.mkdir(parents=True, exist_ok=True)
        json_file.write_text(json.dumps(payload, indent=2))


def _checked_outputs(
    args: argparse.Namespace, experiment: Experiment, modes: list[str]
) -> tuple[Path | None, Path | None, Path]:
    """``--out``, ``--json`` and ``--record`` checked before any work starts
    (:mod:`allocator.cli.outputs`): the out folder (None: a new
    ``results/<name>/<timestamp>/`` after the run), the JSON file, the default results
    base."""
    force = args.force
    out = output_folder("--out", args.out, force) if args.out else None
    json_file = output_file("--json", args.json, force) if args.json else None
    if args.record:
        from allocator.recording.run_recorder import mode_path

        for mode in modes:
            output_file("--record", str(mode_path(args.record, mode, modes)), force)
    return out, json_file, results_base(experiment.name)


def _experiment_command(args: argparse.Namespace) -> int:
    require_extra("sim", f"pcv {args.command}")
    if args.record:
        require_extra("record", f"pcv {args.command} --record")
    require_extra("plot", f"pcv {args.command}")  # the figures in --out (default results/NAME)
    from sim.experiment import load_experiment

    experiment = load_experiment(args.config)  # validate before forking workers
    if args.duration is not None:
        experiment = experiment.with_duration(args.duration)
    modes = [args.mode] if args.command == "run" else (args.modes or list(experiment.modes))
    transport = getattr(args, "transport", "inproc")
    if args.record and transport == "zenoh":
        from allocator.recording.writer import RecordingError

        raise RecordingError(
            "--record: in-process runs only; record a Zenoh session with "
            "`pcv record` (docs/recording.md)"
        )
    if "oracle" in modes and (args.record or transport == "zenoh"):
        from allocator.errors import UnknownModeError

        raise UnknownModeError(
            "oracle: the bound runs in-process on the plant's truth only, without "
            "--record or --transport zenoh (it is not a mode of the allocator node)"
        )
    out, json_file, base = _checked_outputs(args, experiment, modes)
    start = time.perf_counter()
    if transport == "zenoh":
        from concurrent.futures import ThreadPoolExecutor

        from sim.zenoh_run import run_mode_zenoh

        jobs = args.jobs or 1
        print(
            f"{experiment.name}: {experiment.duration:g} s simulated, modes {', '.join(modes)}, "
            f"seed {experiment.seed}, over zenoh (lockstep, {jobs} mode(s) at a time)"
        )
        with ThreadPoolExecutor(jobs) as pool:  # each mode: its own vehicle id, nodes, port
            records = list(
                pool.map(
                    lambda mode: run_mode_zenoh(args.config, mode, args.duration, f"pcv-{mode}"),
                    modes,
                )
            )
    else:
        jobs = getattr(args, "jobs", None) or min(len(modes), os.cpu_count() or 1)
        print(
            f"{experiment.name}: {experiment.duration:g} s simulated, modes {', '.join(modes)}, "
            f"seed {experiment.seed}, {jobs} process(es)"
        )
        records = run_modes(args.config, modes, jobs, args.duration, args.quiet, args.record)
    wall = time.perf_counter() - start
    print(format_table(records, shows_paper_figures(experiment)))
    print(f"wall time {wall:.1f} s")
    _write_outputs(experiment, records, out or new_results_folder(base), json_file, wall, transport)
    return 0


def add_commands(sub: Subparsers) -> None:
    """``compare`` and ``run``."""
    for name, help_text in (
        ("compare", "run several modes of an experiment and compare them"),
        ("run", "run one mode of an experiment"),
    ):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument(
            "config",
            type=config_argument,
            help="experiment file, or a bundled one by name (paper, paper-per-frame)",
        )
        if name == "compare":
            p.add_argument(
                "--modes",
                type=modes_argument("--modes", simulation=True),
                help="comma-separated distinct modes of naive, pd, pinv, qp, and oracle "
                "(the bound: the qp mode on the plant's truth) (default: the file's modes)",
            )
        else:
            p.add_argument(
                "--mode",
                required=True,
                choices=[*(str(mode) for mode in CONTROLLER_MODES), "oracle"],
                help="the controller mode to run, or oracle, the bound (docs/experiments.md, "
                '"The modes")',
            )
        p.add_argument(
            "--out",
            metavar="DIR",
            help="results folder, new or empty (default: a new results/<name>/<time>/, "
            "linked as results/<name>/latest)",
        )
        p.add_argument("--json", metavar="FILE", help="also write the metrics JSON here")
        p.add_argument(
            "--force",
            action="store_true",
            help="overwrite an existing --json or --record file, or the files in --out",
        )
        if name == "compare":
            p.add_argument(
                "--jobs",
                type=positive_int,
                help="parallel processes (default: one per mode, up to the cores)",
            )
        p.add_argument(
            "--duration",
            type=duration_seconds,
            metavar="S",
            help=f"override the simulated time [s] (at most {MAX_DURATION:g})",
        )
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.add_argument(
            "--record",
            metavar="FILE",
            help="record the run to an MCAP file"
            + (" (FILE-<mode>.mcap per mode; docs/recording.md)" if name == "compare" else "")
            + (" (docs/recording.md)" if name == "run" else ""),
        )
        if name == "compare":
            p.add_argument(
                "--transport",
                choices=("inproc", "zenoh"),
                default="inproc",
                help="inproc: one process per mode; zenoh: plant and allocator nodes "
                "as separate processes over loopback Zenoh, lockstep",
            )
        p.set_defaults(handler=_experiment_command)
