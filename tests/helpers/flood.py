"""A frame flood against a running lockstep loop (issue 14, item 2): an allocator node in
a spawned process, the paper's DART plant in this process running lockstep against it,
and a flooder process publishing encoder frames on the node's ``encoders`` key at a
paced rate, started once the loop runs. Measured: the plant's round trips (frame
published -> the command answering it dequeued) before, during and after the flood,
health queries sent to the node during the flood (answered or not, and how fast), the
node's resident memory, and the node's counters afterwards.

Flood kinds:

- ``replay``: one valid frame of the vehicle (seq 1, stamp 1 ms), replayed: stale once
  the loop has passed it;
- ``foreign``: valid frames of 1000 other vehicle ids, in turn.

Used by ``tests/service/test_flood.py`` (bounded) and ``python -m bench.bench_flood``
(the issue's figure: >= 100k frames/s for 10 s). Every session is loopback-only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing
import threading
import time
from typing import Any

import numpy as np

from tests.helpers import PAPER

FLOOD_KINDS = ("replay", "foreign")
WARMUP_PERIODS = 300  #: lockstep periods before the flood starts
HEALTH_INTERVAL = 0.2  # [s] between two health queries during the flood


def flood_payloads(kind: str, vehicle: str) -> list[bytes]:
    """The payloads a flood of ``kind`` cycles through (module docstring)."""
    from allocator import wire

    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)

    def frame(vehicle_id: str, seq: int) -> bytes:
        return wire.encode(
            "encoder_frame",
            wire.EncoderFrame(vehicle_id, seq, seq * 1e-3, np.zeros(8), np.zeros(8), flags),
        )

    if kind == "replay":
        return [frame(vehicle, 1)]
    if kind == "foreign":
        return [frame(f"intruder-{i}", 1000 + i) for i in range(1000)]
    raise ValueError(f"kind: one of {FLOOD_KINDS}. Got: {kind!r}")


def _flooder(
    connect: str,
    key: str,
    payloads: list[bytes],
    rate: float,
    duration: float,
    frames: int | None,
    started,
    result,
) -> None:
    """The flooder process: ``payloads`` in turn on ``key`` at ``rate`` per second (paced in
    chunks of 1 ms) for ``duration`` [s] or ``frames`` frames; puts (sent, wall) in
    ``result``."""
    import zenoh

    from allocator.service.zenoh_config import loopback_config

    with zenoh.open(loopback_config(connect=[connect])) as session:
        publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10.0
        while not publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        chunk = max(1, round(rate * 1e-3))
        n, count = 0, len(payloads)
        limit = frames if frames is not None else round(rate * duration)
        started.set()
        start = time.perf_counter()
        while n < limit:
            for _ in range(min(chunk, limit - n)):
                publisher.put(payloads[n % count])
                n += 1
            ahead = start + n / rate - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
        result.put((n, time.perf_counter() - start))
        publisher.undeclare()


def rss_bytes(pid: int) -> int:
    """Resident memory of process ``pid`` [bytes] (Linux ``/proc``)."""
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for process {pid}")


@dataclasses.dataclass
class FloodResult:
    """What one flood run measured (module docstring); times in seconds."""

    kind: str
    sent: int = 0  #: frames the flooder published
    flood_wall: float = 0.0  #: the flooder's sending time
    round_trips: dict[str, list[float]] = dataclasses.field(
        default_factory=lambda: {"before": [], "during": [], "after": []}
    )
    health_sent: int = 0  #: health queries sent during the flood
    health_latencies: list[float] = dataclasses.field(default_factory=list)  #: answered ones
    rss_before: int = 0  #: the node's RSS when the flood started [bytes]
    rss_max: int = 0  #: its largest RSS during and after the flood [bytes]
    counts: dict[str, int] = dataclasses.field(default_factory=dict)  #: the node's, at the end
    answered: int = 0  #: frames the node answered
    periods: int = 0  #: lockstep periods the plant ran
    error: str | None = None  #: the plant's error (it gave up), if any

    @property
    def rate(self) -> float:
        return self.sent / self.flood_wall if self.flood_wall > 0 else 0.0

    @property
    def rss_growth(self) -> int:
        return self.rss_max - self.rss_before


def run_flood(
    kind: str,
    rate: float,
    duration: float = 10.0,
    frames: int | None = None,
    config: str = str(PAPER),
    mode: str = "pinv",
    vehicle: str = "flood-1",
    after: float = 1.0,
) -> FloodResult:
    """One flood of ``kind`` at ``rate`` frames/s for ``duration`` [s] (or ``frames``
    frames) against a lockstep loop of ``config`` in ``mode``; the loop goes on for
    ``after`` [s] once the flood ended."""
    import zenoh

    from allocator.errors import PcvError
    from allocator.service.waits import ask_health, wait_for_node
    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from pcv_sim.experiment import load_experiment
    from pcv_sim.plant_node import PlantNode, _steps
    from pcv_sim.zenoh_run import _zenoh_allocator_process

    result = FloodResult(kind)
    experiment = load_experiment(config)
    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop_allocator, started, flood_result = context.Event(), context.Event(), context.Queue()
    allocator = context.Process(
        target=_zenoh_allocator_process,
        name="allocator",
        args=(config, mode, vehicle, where, stop_allocator, logging.ERROR),
    )
    allocator.start()
    flooder = context.Process(
        target=_flooder,
        name="flooder",
        args=(
            where,
            f"pcv/{vehicle}/encoders",
            flood_payloads(kind, vehicle),
            rate,
            duration,
            frames,
            started,
            flood_result,
        ),
    )
    stop_plant, warm = threading.Event(), threading.Event()
    phase = ["before"]
    rss_samples: list[int] = []

    def conduct(session: zenoh.Session) -> None:
        """Start the flood when the loop is warm, query health and sample RSS during it,
        stop the plant ``after`` s after it."""
        try:
            warm.wait()
            if stop_plant.is_set():  # the plant gave up before
                return
            result.rss_before = rss_bytes(allocator.pid)
            flooder.start()
            while not started.wait(0.05):
                if not flooder.is_alive():
                    return
            phase[0] = "during"
            while flooder.is_alive() and flood_result.empty():
                asked = time.perf_counter()
                result.health_sent += 1
                if ask_health(session, vehicle, timeout=1.0) is not None:
                    result.health_latencies.append(time.perf_counter() - asked)
                rss_samples.append(rss_bytes(allocator.pid))
                time.sleep(HEALTH_INTERVAL)
            result.sent, result.flood_wall = flood_result.get(timeout=30.0)
            phase[0] = "after"
            end = time.monotonic() + after
            while time.monotonic() < end:
                rss_samples.append(rss_bytes(allocator.pid))
                time.sleep(HEALTH_INTERVAL)
        finally:
            stop_plant.set()

    try:
        with zenoh.open(loopback_config(connect=[where])) as session:
            node = PlantNode(session, experiment, vehicle)
            wait = node._command_for

            def command_for(seq: int, stop: threading.Event, timeout: float) -> Any:
                sent = node.frame_sent
                command = wait(seq, stop, timeout)
                if command is not None:
                    result.round_trips[phase[0]].append(time.perf_counter() - sent)
                return command

            def on_step(k: int, _command: Any, _truth: Any) -> None:
                result.periods = k + 1
                if k + 1 == WARMUP_PERIODS:
                    warm.set()

            node._command_for = command_for  # type: ignore[method-assign]
            conductor = threading.Thread(target=conduct, args=(session,), daemon=True)
            conductor.start()
            try:
                node.run_lockstep(_steps(experiment), stop_plant, on_step)
            except PcvError as exc:
                result.error = f"{type(exc).__name__}: {exc}"
            finally:
                stop_plant.set()
                warm.set()
                conductor.join(60.0)
                with contextlib.suppress(PcvError):  # the node's counters, however loaded
                    report = wait_for_node(session, vehicle, timeout=30.0)
                    if report is not None:
                        result.counts, result.answered = report["counts"], report["answered"]
                node.close()
    finally:
        stop_allocator.set()
        for process in (flooder, allocator):
            if process.pid is not None:
                process.join(15.0)
                if process.is_alive():
                    process.terminate()
                    process.join(5.0)
    result.rss_max = max([result.rss_before, *rss_samples])
    return result
