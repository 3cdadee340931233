"""A soak of the service in realtime (issue 14): memory and deadlines over a long run.

::

    python -m bench.bench_soak [--config configs/paper.toml] [--mode qp]
                               [--duration 1800] [--periods 0.001] [--warmup 60]
                               [--sample-interval 5] [--rest 10] [--progress 60]
                               [--cpus PLANT,ALLOCATOR] [--realtime] [--json FILE]

For each control period in ``--periods`` [s]: an allocator node (``pcv serve``'s code)
and the plant node on the realtime clock (``pcv plant --clock realtime``'s code), each
in a spawned process of its own, over Zenoh on 127.0.0.1
(:mod:`bench.realtime_service`, shared with ``bench/bench_realtime.py``), for
``--duration`` s of plant time. This process plays the user: it sends the vehicle a
new trajectory every leg through the Zenoh client API (a replace on
``pcv/<vehicle>/trajectory``, confirmed by an empty mode query, as ``pcv drive``
does), samples both processes' resident memory (``/proc/PID/status`` ``VmRSS``) every
``--sample-interval`` s, and asks the allocator for its health at the end.

The route (:class:`Route`): the experiment's trajectory out (the node starts on it,
from its config), the same segments turned around back to the start, out again, ...;
each leg followed by ``--rest`` s at rest, in which the next leg is sent, starting at
the leg's plant stamp (so every replace starts where the vehicle stands, within the
node's ``max_start_distance``). The plant measures the tracking error against the same
route from its truth, streaming (a running mean and maximum: nothing is stored per
period).

At the end (or on Ctrl-C / SIGTERM: both children are stopped and what was measured
so far is printed, marked interrupted) it prints a table: plant time and wall time,
periods on time / late / held (they sum to the periods) and missed deadlines (a period
ending more than one period late), each process's RSS at the end of the warm-up
(``--warmup`` s of plant time) and at the end, its growth and trend, the tracking
error, the legs sent, the plant's and the allocator's health counters, and PASS/FAIL
for each target of issue 14: at least 1800 s, RSS growth < 1 % per process, missed
deadlines <= 0.1 % of the periods, every leg accepted. Exit code 0 if all pass, 1 if
one fails, 130 if interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import platform
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.realtime_service import (
    allocator_node,
    parse_cpus,
    realtime_experiment,
    run_plant_realtime,
    start_allocator,
    stop_process,
)
from tests.helpers.flood import rss_bytes

ROOT = Path(__file__).resolve().parents[1]

TARGET_DURATION = 1800.0  #: [s] of plant time, issue 14
TARGET_RSS_GROWTH = 1.0  #: [%] per process, from the warm-up's end to the end
TARGET_MISSED = 0.1  #: [%] of the periods
TICK = 0.1  #: [s] how often the user checks the plant's progress
REPORT_TIMEOUT = 30.0  #: [s] wait for the plant's report once it was asked to stop
HEALTH_TIMEOUT = 30.0  #: [s] wait for the allocator's health report at the end
MB = 1024 * 1024
#: [s] of plant time: the RSS after the warm-up and at the end are the medians of the samples
#: in this window after the warm-up and in the last one (a third of the run after the
#: warm-up if shorter): a backlog under load moves a single sample by up to ~1 %
RSS_WINDOW = 60.0


class Route:
    """The soak's trajectory: ``outbound`` (x, y, psi in W) and its return leg (the same
    segments turned by pi, from the outbound end pose: they end where the outbound
    started) in turn, leg ``i`` starting at plant stamp ``i * cycle``, ``cycle`` = the
    leg's duration + ``rest`` [s] (the reference holds still after a leg's end).

    Raises:
        InputError: a segment that cannot be turned around (waypoints), or a blend or
            stop ramp (the wire carries segments only, as for ``pcv drive``).
    """

    def __init__(self, outbound: Any, rest: float) -> None:
        from allocator.control.trajectory import Hold, Trajectory
        from allocator.errors import InputError

        if outbound.blend > 0.0 or outbound.stop_ramp > 0.0:
            raise InputError("trajectory", "the soak's legs go over the wire: no blend, stop_ramp")
        back = []
        for index, segment in enumerate(outbound.segments):
            if isinstance(segment, Hold):
                back.append(segment)
            elif hasattr(segment, "direction"):
                turned = math.remainder(segment.direction + math.pi, 2.0 * math.pi)
                back.append(dataclasses.replace(segment, direction=turned))
            else:
                raise InputError(
                    f"segments[{index}]",
                    f"the soak's return leg turns segments around: a {type(segment).__name__} "
                    "has no direction",
                )
        end = outbound.reference(float(outbound.duration)).pose
        self.legs = (
            Trajectory(list(outbound.segments), outbound.start_pose),
            Trajectory(back, end),
        )
        self.rest = rest
        self.cycle = outbound.duration + rest

    def leg(self, index: int) -> Any:
        """Leg ``index`` (0: out, 1: back, 2: out, ...)."""
        return self.legs[index % 2]

    def start(self, index: int) -> float:
        """Plant stamp [s] of leg ``index``'s t = 0."""
        return index * self.cycle

    def pose(self, t: float) -> np.ndarray:
        """Desired pose (x, y, psi) at plant time ``t`` [s]."""
        index = max(0, math.floor(t / self.cycle))
        return self.leg(index).reference(t - self.start(index)).pose


@dataclasses.dataclass
class Sample:
    """One RSS sample: plant time [s] and each process's resident memory [bytes]."""

    t: float
    plant: int
    allocator: int


@dataclasses.dataclass
class SoakResult:
    """What one soak measured (module docstring); times in seconds, memory in bytes (MiB in the table)."""

    period: float
    duration: float  #: asked, of plant time
    warmup: float
    mode: str
    interrupted: bool = False
    problems: list[str] = dataclasses.field(default_factory=list)
    periods: int = 0  #: run, from the plant's report (else its progress)
    on_time: int | None = None
    late: int | None = None
    held: int | None = None
    missed_deadlines: int | None = None
    wall: float = 0.0  #: from the plant's first period to its last
    error_mean_cm: float | None = None
    error_max_cm: float | None = None
    legs_sent: int = 0  #: replaces sent (leg 0 is the node's configured trajectory)
    legs_confirmed: int = 0
    plant_counts: dict[str, int] = dataclasses.field(default_factory=dict)
    allocator_counts: dict[str, int] = dataclasses.field(default_factory=dict)
    allocator_answered: int | None = None
    samples: list[Sample] = dataclasses.field(default_factory=list)
    load_start: float = 0.0
    load_end: float = 0.0

    @property
    def plant_time(self) -> float:
        return self.periods * self.period

    def _after_warmup(self) -> list[Sample]:
        return [s for s in self.samples if s.t >= self.warmup]

    def rss(self, process: str, where: str) -> tuple[float, float, float] | None:
        """``process``'s RSS [bytes] ``where`` = ``"warm"`` (the window after the
        warm-up), ``"end"`` (the last window) or ``"peak"`` (the largest after the
        warm-up), with the window's first and last sample times [s]; a window's RSS is
        the median of its samples (:data:`RSS_WINDOW`). None: under 2 samples after the
        warm-up."""
        after = self._after_warmup()
        if len(after) < 2:
            return None
        if where == "peak":
            top = max(after, key=lambda s: getattr(s, process))
            return float(getattr(top, process)), top.t, top.t
        window = min(RSS_WINDOW, (after[-1].t - after[0].t) / 3)
        if where == "warm":
            chosen = [s for s in after if s.t <= after[0].t + window]
        else:
            chosen = [s for s in after if s.t >= after[-1].t - window]
        median = float(np.median([getattr(s, process) for s in chosen]))
        return median, chosen[0].t, chosen[-1].t

    def growth(self, process: str) -> float | None:
        """RSS growth [%] of ``process`` from the window after the warm-up to the last."""
        warm, end = self.rss(process, "warm"), self.rss(process, "end")
        if warm is None or end is None:
            return None
        return 100.0 * (end[0] - warm[0]) / warm[0]

    def trend(self, process: str) -> float | None:
        """Least-squares RSS slope [MiB/h] of ``process`` over the samples after warm-up."""
        points = [(s.t, getattr(s, process)) for s in self.samples if s.t >= self.warmup]
        if len(points) < 3:
            return None
        t, rss = np.array(points, dtype=float).T
        return float(np.polyfit(t, rss, 1)[0]) * 3600.0 / MB

    def targets(self) -> dict[str, bool]:
        """PASS (True) or FAIL of each target."""
        missed = self.missed_deadlines
        growth = {p: self.growth(p) for p in ("plant", "allocator")}
        return {
            "duration": self.plant_time >= TARGET_DURATION,
            "missed deadlines": missed is not None
            and self.periods > 0
            and 100.0 * missed / self.periods <= TARGET_MISSED,
            **{
                f"{p} RSS growth": g is not None and g < TARGET_RSS_GROWTH
                for p, g in growth.items()
            },
            "legs accepted": self.legs_confirmed == self.legs_sent
            and not any(name.startswith("trajectory:") for name in self.allocator_counts),
        }

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["plant_time"] = self.plant_time
        out["rss"] = {
            p: {where: self.rss(p, where) for where in ("warm", "end", "peak")}
            for p in ("plant", "allocator")
        }
        out["growth_pct"] = {p: self.growth(p) for p in ("plant", "allocator")}
        out["trend_mb_per_h"] = {p: self.trend(p) for p in ("plant", "allocator")}
        out["targets"] = self.targets()
        return out


class _RunningError:
    """Mean and maximum of a stream of errors [m], nothing stored per value."""

    def __init__(self) -> None:
        self.n, self.total, self.max = 0, 0.0, 0.0

    def add(self, error: float) -> None:
        self.n += 1
        self.total += error
        if error > self.max:
            self.max = error


def _stop_with_parent(stop: Any) -> None:
    """In a child: ignore SIGINT (Ctrl-C reaches the whole process group; the parent
    stops the children by their events), and set ``stop`` if the parent goes away
    (however it ended)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        stop.set()

    threading.Thread(target=watch, name="soak-parent-watch", daemon=True).start()


def _allocator(
    path: str,
    mode: str,
    vehicle: str,
    listen: str,
    period: float,
    stop: Any,
    cpu: int | None = None,
    realtime: bool = False,
    spin: float | None = None,
) -> None:
    """The allocator process: :func:`bench.realtime_service.allocator_node`."""
    _stop_with_parent(stop)
    allocator_node(path, mode, vehicle, listen, period, stop, cpu, realtime, spin)


def _plant(
    config: str,
    duration: float,
    period: float,
    connect: str,
    vehicle: str,
    rest: float,
    stop: Any,
    progress: Any,
    report: multiprocessing.connection.Connection,
    cpu: int | None,
    realtime: bool,
) -> None:
    """The plant process: the realtime plant node, its tracking error against the
    :class:`Route` streamed; ``progress.value`` = periods run so far; sends its report
    (counts, health, error, wall) through ``report`` when it ends."""
    _stop_with_parent(stop)
    logging.basicConfig(level=logging.WARNING)
    try:
        experiment = realtime_experiment(config, duration, period)
        route = Route(experiment.trajectory, rest)
        errors = _RunningError()
        clock: list[float] = []

        def on_step(k: int, _command: Any, truth: Any) -> None:
            desired, actual = route.pose((k + 1) * period), truth.pose
            errors.add(math.hypot(desired[0] - actual[0], desired[1] - actual[1]))
            progress.value = k + 1
            if k == 0:
                clock.append(time.perf_counter())

        counts, health = run_plant_realtime(
            experiment, connect, vehicle, stop, on_step, cpu, realtime
        )
        wall = time.perf_counter() - clock[0] if clock else 0.0
        report.send(
            {
                "counts": counts,
                "health": health,
                "wall": wall,
                "error_mean_cm": 100 * errors.total / errors.n if errors.n else None,
                "error_max_cm": 100 * errors.max if errors.n else None,
            }
        )
    except Exception as exc:
        report.send({"problem": f"plant: {type(exc).__name__}: {exc}"})
        raise


def _send_leg(session: Any, publisher: Any, vehicle: str, leg: Any, start: float) -> bool:
    """Replace the node's trajectory with ``leg`` from plant stamp ``start`` [s], then an
    empty mode query (the node handles its inputs in order: once answered, the leg was
    handled); True if answered."""
    from allocator import wire
    from allocator.service.drive import QUERY_TIMEOUT
    from allocator.wire import MessageKind
    from allocator.wire.keys import vehicle_keys

    update = wire.TrajectoryUpdate.from_trajectory(leg, start_stamp=start)
    publisher.put(wire.encode(MessageKind.TRAJECTORY, update))
    replies = session.get(
        vehicle_keys(vehicle).mode,
        timeout=QUERY_TIMEOUT,
        payload=wire.encode(MessageKind.MODE_REQUEST, wire.ModeRequest()),
    )
    return any(reply.ok is not None for reply in replies)


def soak(
    config: str,
    mode: str,
    duration: float,
    period: float,
    warmup: float = 60.0,
    interval: float = 5.0,
    rest: float = 10.0,
    progress_every: float = 60.0,
    vehicle: str = "soak-1",
    cpus: tuple[int, int] | None = None,
    realtime: bool = False,
    out: Any = None,
) -> SoakResult:
    """One soak (module docstring); progress lines (``# ...``) to ``out`` (stdout).
    Ctrl-C or SIGTERM (see :func:`main`) ends it early: the result is then marked
    ``interrupted``, both children are stopped either way."""
    import zenoh

    from allocator.errors import NodeNotAnswering
    from allocator.service.waits import wait_for_node
    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from allocator.wire.keys import vehicle_keys

    out = out or sys.stdout
    result = SoakResult(period, duration, warmup, mode, load_start=os.getloadavg()[0])
    route = Route(realtime_experiment(config, duration, period).trajectory, rest)
    steps = round(duration / period)
    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop_allocator, stop_plant = context.Event(), context.Event()
    progress = context.RawValue("q", 0)
    receiver, sender = context.Pipe(duplex=False)
    allocator = plant = None
    report: dict[str, Any] | None = None

    def say(line: str) -> None:
        print(line, file=out, flush=True)

    def sample() -> None:  # while the plant runs (not once it is closing)
        assert plant is not None and allocator is not None
        if progress.value >= steps:
            return
        with contextlib.suppress(OSError, RuntimeError):  # a process ended meanwhile
            result.samples.append(
                Sample(progress.value * period, rss_bytes(plant.pid), rss_bytes(allocator.pid))
            )

    try:
        try:
            allocator = start_allocator(
                context,
                config,
                mode,
                vehicle,
                where,
                period,
                stop_allocator,
                cpus and cpus[1],
                realtime,
                target=_allocator,
            )
            plant = context.Process(
                target=_plant,
                name="plant",
                args=(
                    config,
                    duration,
                    period,
                    where,
                    vehicle,
                    rest,
                    stop_plant,
                    progress,
                    sender,
                    cpus and cpus[0],
                    realtime,
                ),
            )
            plant.start()
            with zenoh.open(loopback_config(connect=[where])) as session:
                publisher = session.declare_publisher(vehicle_keys(vehicle).trajectory)
                try:
                    running = False
                    next_sample = next_line = 0.0
                    leg = 1
                    while plant.is_alive() and not receiver.poll():
                        now = time.monotonic()
                        t = progress.value * period
                        if not running and progress.value > 0:
                            running = True
                            next_sample, next_line = now, now + progress_every
                            say(
                                f"# running: allocator pid {allocator.pid}, plant pid "
                                f"{plant.pid}, {period * 1e3:g} ms periods"
                            )
                        if running and now >= next_sample:
                            sample()
                            next_sample += interval
                        if running and now >= next_line:
                            next_line += progress_every
                            last = result.samples[-1] if result.samples else None
                            say(
                                f"# t {t:.0f} s: RSS plant / allocator "
                                + (
                                    f"{last.plant / MB:.1f} / {last.allocator / MB:.1f} MiB"
                                    if last
                                    else "-"
                                )
                                + f", legs sent {result.legs_sent}, load average "
                                f"{os.getloadavg()[0]:.2f}"
                            )
                        if t >= route.start(leg) - rest / 2 and t < duration:
                            result.legs_sent += 1
                            if _send_leg(
                                session, publisher, vehicle, route.leg(leg), route.start(leg)
                            ):
                                result.legs_confirmed += 1
                            leg += 1
                        time.sleep(TICK)
                except KeyboardInterrupt:
                    result.interrupted = True
                    _ignore_signals()
                stop_plant.set()
                if receiver.poll(REPORT_TIMEOUT):
                    report = receiver.recv()
                try:  # the node's counters, however loaded the machine
                    health = wait_for_node(session, vehicle, HEALTH_TIMEOUT)
                except NodeNotAnswering as exc:
                    result.problems.append(f"allocator health: {exc}")
                else:
                    assert health is not None  # no stop event: an answer or the timeout
                    result.allocator_counts = health["counts"]
                    result.allocator_answered = health.get("answered")
        except KeyboardInterrupt:
            result.interrupted = True
            _ignore_signals()
    finally:
        for process, stop in ((plant, stop_plant), (allocator, stop_allocator)):
            if process is not None:
                stop_process(process, stop)
        if report is None and receiver.poll():
            report = receiver.recv()
    _take_report(result, report, progress.value)
    result.load_end = os.getloadavg()[0]
    return result


def _ignore_signals() -> None:
    """After the first Ctrl-C / SIGTERM: let the shutdown finish (it has timeouts)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _take_report(result: SoakResult, report: dict[str, Any] | None, progress: int) -> None:
    if report is None:
        result.periods = progress
        result.problems.append("the plant process ended without a report")
        return
    if "problem" in report:
        result.periods = progress
        result.problems.append(report["problem"])
        return
    counts = report["counts"]
    result.periods = counts["periods"]
    result.on_time, result.late, result.held = counts["on_time"], counts["late"], counts["held"]
    result.missed_deadlines = counts["missed_deadlines"]
    result.plant_counts = report["health"]
    result.wall = report["wall"]
    result.error_mean_cm, result.error_max_cm = report["error_mean_cm"], report["error_max_cm"]


def _share(count: int | None, periods: int) -> str:
    if count is None:
        return "-"
    return f"{count} ({100 * count / periods:.3f} %)" if periods else str(count)


def _rss(result: SoakResult, process: str) -> str:
    warm, end, peak = (result.rss(process, where) for where in ("warm", "end", "peak"))
    if warm is None or end is None or peak is None:
        return "-"
    return (
        f"{warm[0] / MB:.1f} (median, t {warm[1]:.0f}-{warm[2]:.0f} s) / {end[0] / MB:.1f} "
        f"(t {end[1]:.0f}-{end[2]:.0f} s) / {peak[0] / MB:.1f} (t {peak[1]:.0f} s)"
    )


def _signed(value: float | None, unit: str, digits: int = 2) -> str:
    return "-" if value is None else f"{value:+.{digits}f} {unit}"


def _counter_rows(node: str, counts: dict[str, int]) -> list[tuple[str, str, str, str]]:
    """A summary row of ``node``'s health counters (rejected inputs, fallbacks, other
    events), then a row per counter (``"<node>: <kind>: <reason>"``)."""
    from allocator.service.health import REJECTED_KINDS

    kinds = {name: name.split(":", 1)[0] for name in counts}
    rejected = sum(n for name, n in counts.items() if kinds[name] in REJECTED_KINDS)
    fallbacks = sum(n for name, n in counts.items() if kinds[name] == "fallback")
    other = sum(counts.values()) - rejected - fallbacks
    summary = f"{rejected} rejected inputs, {fallbacks} fallbacks, {other} other events"
    rows = [(f"{node} counters", summary, "", "")]
    return rows + [(f"{node}: {name}", str(n), "", "") for name, n in sorted(counts.items())]


def table(result: SoakResult) -> list[str]:
    """The result as a markdown table: ``| quantity | value | target | result |``."""
    verdict = {name: "PASS" if ok else "FAIL" for name, ok in result.targets().items()}
    n = result.periods
    rows = [
        (
            "duration (plant time)",
            f"{result.plant_time:.1f} s ({n} periods of {result.period * 1e3:g} ms; wall "
            f"{result.wall:.1f} s)",
            f">= {TARGET_DURATION:g} s",
            verdict["duration"],
        ),
        ("on time", _share(result.on_time, n), "", ""),
        ("late", _share(result.late, n), "", ""),
        ("held", _share(result.held, n), "", ""),
        (
            "missed deadlines",
            _share(result.missed_deadlines, n),
            f"<= {TARGET_MISSED:g} %",
            verdict["missed deadlines"],
        ),
    ]
    for process in ("plant", "allocator"):
        rows += [
            (
                f"{process} RSS after warm-up / at the end / peak [MiB]",
                _rss(result, process),
                "",
                "",
            ),
            (
                f"{process} RSS growth",
                f"{_signed(result.growth(process), '%', 3)} (trend "
                f"{_signed(result.trend(process), 'MiB/h')})",
                f"< {TARGET_RSS_GROWTH:g} %",
                verdict[f"{process} RSS growth"],
            ),
        ]
    error = (
        "-"
        if result.error_mean_cm is None or result.error_max_cm is None
        else f"{result.error_mean_cm:.2f} / {result.error_max_cm:.2f}"
    )
    rows += [
        ("tracking error mean / max [cm]", error, "", ""),
        (
            "trajectory legs sent / confirmed",
            f"{result.legs_sent} / {result.legs_confirmed}",
            "all accepted",
            verdict["legs accepted"],
        ),
        ("allocator frames answered", str(result.allocator_answered or "-"), "", ""),
        *_counter_rows("plant", result.plant_counts),
        *_counter_rows("allocator", result.allocator_counts),
        (
            "load average start / end",
            f"{result.load_start:.2f} / {result.load_end:.2f}",
            "",
            "",
        ),
    ]
    lines = ["| quantity | value | target | result |", "|---|---|---|---|"]
    lines += [f"| {' | '.join(row)} |" for row in rows]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    parser.add_argument("--mode", default="qp")
    parser.add_argument("--duration", type=float, default=TARGET_DURATION, help="plant time [s]")
    parser.add_argument("--periods", default="0.001", help="control periods [s], comma-separated")
    parser.add_argument(
        "--warmup", type=float, default=60.0, help="plant time [s] before the RSS baseline"
    )
    parser.add_argument("--sample-interval", type=float, default=5.0, help="RSS samples [s]")
    parser.add_argument("--rest", type=float, default=10.0, help="at rest after each leg [s]")
    parser.add_argument("--progress", type=float, default=60.0, help="progress lines [s]")
    parser.add_argument(
        "--cpus", metavar="PLANT,ALLOCATOR", help="pin the plant and the allocator (e.g. 0,1)"
    )
    parser.add_argument("--realtime", action="store_true", help="ask both for SCHED_FIFO")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    cpus = parse_cpus(parser, args.cpus)
    if not 0 < args.warmup < args.duration:
        parser.error(f"--warmup {args.warmup:g}: must be in (0, --duration {args.duration:g})")
    if args.rest <= 2 * TICK:
        parser.error(
            f"--rest {args.rest:g}: must be above {2 * TICK:g} s (the next leg is sent in it)"
        )
    import importlib.metadata

    print(
        f"# soak, mode {args.mode}, {args.duration:g} s of plant time per run, warm-up "
        f"{args.warmup:g} s, RSS every {args.sample_interval:g} s; Zenoh "
        f"{importlib.metadata.version('eclipse-zenoh')}, Python {platform.python_version()}, "
        f"{multiprocessing.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start; "
        f"CPUs (plant, allocator) {cpus or 'not pinned'}, SCHED_FIFO asked: {args.realtime}",
        flush=True,
    )
    previous = signal.signal(signal.SIGTERM, _interrupt)
    results: list[SoakResult] = []
    try:
        for period in (float(p) for p in args.periods.split(",")):
            result = soak(
                args.config,
                args.mode,
                args.duration,
                period,
                args.warmup,
                args.sample_interval,
                args.rest,
                args.progress,
                cpus=cpus,
                realtime=args.realtime,
            )
            results.append(result)
            print(
                f"\n## {1 / period:.0f} Hz"
                + (" (INTERRUPTED: partial)" if result.interrupted else ""),
                flush=True,
            )
            print("\n".join(table(result)), flush=True)
            for problem in result.problems:
                print(f"# problem: {problem}", flush=True)
            if result.interrupted:
                break
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.json:
        Path(args.json).write_text(json.dumps([r.to_json() for r in results], indent=2))
    print(f"# load average {os.getloadavg()[0]:.2f} at the end", flush=True)
    if any(r.interrupted for r in results):
        return 130
    return 0 if all(all(r.targets().values()) and not r.problems for r in results) else 1


def _interrupt(_signum: int, _frame: Any) -> None:
    """SIGTERM as Ctrl-C: the soak stops its children and prints what it has."""
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
