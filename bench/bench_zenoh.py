"""The service's cost over Zenoh, in one run: ping-pong, lockstep step, in-process step.

::

    python -m bench.bench_zenoh [--config configs/paper.toml] [--mode pinv]
                                [--duration 3] [--samples 2000] [--rate 1000]
                                [--cpus PLANT,ALLOCATOR]

(a) a bare Zenoh ping-pong between this process and a spawned echo process on a free
    loopback port: a payload of an encoder frame's encoded size, paced at ``--rate``,
    ``--samples`` round trips after a warm-up. Each side receives the way its node
    does: the echo as the allocator node (its loop polling a FIFO channel for
    ``FRAME_SPIN`` after each answer, then blocked in its ``recv()``), this side as the
    plant node (a FIFO channel polled for ``COMMAND_SPIN`` after each ping, then in
    sleeps of ``COMMAND_SLICE``: ``pcv_sim.plant_node.next_sample``); both publish with
    congestion control BLOCK, express. (a') the same with this side receiving through a
    callback and a ``queue.Queue``, as the plant node did before (the baseline of the
    earlier figures).
(b) the lockstep step over Zenoh: an allocator node (``pcv serve``'s code) in a spawned
    process, the plant node (``pcv plant --clock lockstep``'s code) here, ``--duration``
    simulated seconds of ``--mode``; one sample per period, from one frame published to
    the next (wait for the command, plant step, truth, publish): steps - 1 samples.
    The allocator's split rows (b2, b3) are its states' timings: (b2) from the frame taken
    out of its inbox to the command published. The plant records the allocator's
    states, as ``pcv compare --transport zenoh`` does; (b') the same with nobody
    subscribing to them (as on a vehicle: the allocator then builds no state).
(c) the same controller + plant loop in this process (as ``pcv_sim.experiment.run_mode``):
    ``Controller.step``, ``plant.step``, ``plant.truth`` per period.

``--cpus 0,1`` pins this process (ping, plant) to CPU 0 and the spawned one (echo,
allocator) to CPU 1 (``pcv plant`` / ``pcv serve`` ``--cpu``), for every row but (c).
Prints a markdown table; the per-step overhead is (b) - (c), as a ratio to the
ping-pong median (issue 4's target: <= 1.5x). Every session is loopback-only
(``allocator.service.zenoh_config.loopback_config``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import multiprocessing
import os
import platform
import queue
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

PING, PONG = "bench/ping", "bench/pong"
WARMUP = 200


def frame_payload_size() -> int:
    """Bytes of an encoded ``EncoderFrame`` with nonzero values (every field present)."""
    from allocator import wire

    rng = np.random.default_rng(0)
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    return len(
        wire.encode(
            "encoder_frame",
            wire.EncoderFrame(
                "pcv-1", 123456, 123.456, rng.normal(size=8), rng.normal(size=8), flags
            ),
        )
    )


def _echo(listen: str, stop, channel: bool = True, cpu: int | None = None) -> None:
    """The pong process: echo every ping as the allocator node receives its frames (FIFO
    channel -> the main thread polling it for ``FRAME_SPIN`` after each answer with the
    node's :class:`~allocator.service.spin.Spin`, then its ``recv()``; a watcher closes it
    on ``stop``)."""
    import zenoh

    from allocator.service.node import FRAME_INBOX, FRAME_SPIN
    from allocator.service.process_tuning import tune_process
    from allocator.service.spin import Spin

    tune_process(cpu)
    from allocator.service.zenoh_config import loopback_config

    with zenoh.open(loopback_config(listen=[listen])) as session:
        if not channel:  # as the node received before issue 14: callback -> queue -> main
            _echo_callback(session, stop)
            return
        sub = session.declare_subscriber(PING, zenoh.handlers.FifoChannel(FRAME_INBOX))
        inbox = sub.handler
        pub = session.declare_publisher(
            PONG, congestion_control=zenoh.CongestionControl.BLOCK, express=True
        )
        watcher = threading.Thread(target=lambda: stop.wait() and sub.undeclare(), daemon=True)
        watcher.start()
        spin = Spin(FRAME_SPIN)
        while True:
            try:
                sample = inbox.try_recv()
                if sample is None:
                    sample = spin.poll(inbox.try_recv, math.inf)  # as the node does
                payload = (inbox.recv() if sample is None else sample).payload.to_bytes()
            except zenoh.ZError:  # closed: stopped
                break
            pub.put(payload)
        watcher.join()
        pub.undeclare()


def _echo_callback(session, stop) -> None:  # (a') of earlier runs; kept for A/B runs
    import zenoh

    inbox: queue.Queue = queue.Queue()
    sub = session.declare_subscriber(PING, lambda s: inbox.put(s.payload.to_bytes()))
    pub = session.declare_publisher(
        PONG, congestion_control=zenoh.CongestionControl.BLOCK, express=True
    )
    while not stop.is_set():
        try:
            payload = inbox.get(timeout=0.1)
        except queue.Empty:
            continue
        pub.put(payload)
    pub.undeclare()
    sub.undeclare()


def ping_pong(
    samples: int,
    rate: float,
    size: int,
    channel: bool = True,
    cpu: int | None = None,
    ping_channel: bool = True,
) -> np.ndarray:
    """Round-trip times [s] of ``samples`` paced pings to a spawned echo process
    (``channel``: the echo receives as the allocator node does; else through a callback
    and a queue, as both nodes did before issue 14; ``ping_channel``: this side receives
    as the plant node does, else through a callback and a queue, as it did before)."""
    import zenoh

    from allocator.service.spin import Spin
    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from pcv_sim.plant_node import COMMAND_INBOX, COMMAND_SPIN, next_sample

    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop = context.Event()
    echo = context.Process(target=_echo, args=(where, stop, channel, cpu), name="pong")
    echo.start()
    inbox: queue.Queue = queue.Queue()
    rtts = np.empty(samples)
    payload = bytes(size)
    period = 1.0 / rate
    try:
        with zenoh.open(loopback_config(connect=[where])) as session:
            if ping_channel:
                sub = session.declare_subscriber(PONG, zenoh.handlers.FifoChannel(COMMAND_INBOX))
                channel_inbox = sub.handler
                spin = Spin(COMMAND_SPIN)

                def receive(timeout: float) -> None:
                    now = time.monotonic()
                    sample = next_sample(channel_inbox, now + timeout, spin, now + COMMAND_SPIN)
                    if sample is None:
                        raise queue.Empty
                    sample.payload.to_bytes()

                def drain() -> None:
                    while channel_inbox.try_recv() is not None:
                        pass
            else:
                sub = session.declare_subscriber(PONG, lambda s: inbox.put(s.payload.to_bytes()))

                def receive(timeout: float) -> None:
                    inbox.get(timeout=timeout)

                def drain() -> None:
                    while not inbox.empty():
                        inbox.get_nowait()

            pub = session.declare_publisher(
                PING, congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            deadline = time.monotonic() + 30.0
            while True:  # until the echo answers (its subscriber and ours are known)
                if time.monotonic() > deadline:
                    raise RuntimeError("the echo process did not answer within 30 s")
                pub.put(payload)
                try:
                    receive(0.2)
                    break
                except queue.Empty:
                    continue
            drain()
            next_send = time.perf_counter()
            for i in range(-WARMUP, samples):
                while (left := next_send - time.perf_counter()) > 0:
                    time.sleep(left)
                start = time.perf_counter()
                pub.put(payload)
                receive(10.0)
                if i >= 0:
                    rtts[i] = time.perf_counter() - start
                next_send = max(next_send + period, time.perf_counter())
            pub.undeclare()
            sub.undeclare()
    finally:
        stop.set()
        echo.join(10.0)
        if echo.is_alive():
            echo.terminate()
            echo.join(5.0)
    return rtts


def lockstep_zenoh(
    config: str,
    mode: str,
    duration: float,
    vehicle: str = "bench-1",
    cpu: int | None = None,
    record_state: bool = True,
):
    """A lockstep run over Zenoh (allocator spawned, plant here), per period [s]:
    ``period`` from one published frame to the next; the allocator's ``latency`` from
    a frame taken out of its inbox to its command published and its ``compute``, the
    controller step (from the states' timings); the plant's ``round_trip`` from a frame
    published to the command answering it dequeued (decoded), its ``decode`` of that
    command, ``step`` (drivers and DART), ``frame_out`` (the next frame encoded and
    published) and ``truth_out`` (the truth read, encoded and published after it).
    ``record_state`` False: nobody subscribes to the allocator's state (as on a vehicle;
    ``pcv compare --transport zenoh`` records it), and only ``period`` is measured."""
    import zenoh

    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from pcv_sim.experiment import load_experiment
    from pcv_sim.plant_node import PlantNode, _steps
    from pcv_sim.zenoh_run import _zenoh_allocator_process

    experiment = dataclasses.replace(load_experiment(config), duration=duration)
    steps = _steps(experiment)
    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop_allocator = context.Event()
    allocator = context.Process(
        target=_zenoh_allocator_process,
        name="allocator",
        args=(config, mode, vehicle, where, stop_allocator, logging.WARNING, cpu),
    )
    allocator.start()
    marks = np.empty(steps)
    sent = np.empty(steps)  # frame k published
    answered = np.empty(steps)  # command answering frame k dequeued by the plant
    decode, step_start, step_end, next_sent = (np.empty(steps) for _ in range(4))
    try:
        with zenoh.open(loopback_config(connect=[where])) as session:
            node = PlantNode(session, experiment, vehicle, record_state=record_state)
            wait, accept, plant_step = node._command_for, node._accept, node.plant.step
            last_decode = [0.0]

            def timed_accept(sample):
                start = time.perf_counter()
                command = accept(sample)
                last_decode[0] = time.perf_counter() - start
                return command

            def command_for(seq, stop, timeout):
                sent[seq] = node.frame_sent
                command = wait(seq, stop, timeout)
                answered[seq] = time.perf_counter()
                decode[seq] = last_decode[0]
                return command

            def timed_step(torques):
                k = node.frames - 1  # the period of frame k
                step_start[k] = time.perf_counter()
                frame = plant_step(torques)
                step_end[k] = time.perf_counter()
                return frame

            node._command_for, node._accept, node.plant.step = command_for, timed_accept, timed_step

            def on_step(k, _command, _truth) -> None:
                marks[k] = time.perf_counter()  # frame k + 1 and its truth just published
                next_sent[k] = node.frame_sent

            try:
                node.run_lockstep(steps, threading.Event(), on_step)
                states = node.states(steps, threading.Event()) if record_state else {}
            finally:
                node.close()
    finally:
        stop_allocator.set()
        allocator.join(10.0)
        if allocator.is_alive():
            allocator.terminate()
            allocator.join(5.0)
    if not record_state:
        return {"period": np.diff(marks)}
    timings = [states[k].timings for k in range(1, steps) if k in states]
    return {
        "period": np.diff(marks),
        "latency": np.array([t.latency for t in timings]),
        "compute": np.array([t.compute for t in timings]),
        "round_trip": (answered - sent)[1:],
        "decode": decode[1:],
        "step": (step_end - step_start)[1:],
        "frame_out": (next_sent - step_end)[1:],
        "truth_out": (marks - next_sent)[1:],
    }


def lockstep_inproc(config: str, mode: str, duration: float) -> np.ndarray:
    """Per-period wall times [s] of the same loop in this process (``run_mode``'s
    loop body: controller step, plant step, truth, next reference; logging excluded)."""
    from pcv_sim.experiment import load_experiment, run_mode

    experiment = dataclasses.replace(load_experiment(config), duration=duration)
    return run_mode(experiment, mode).step_time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    parser.add_argument("--mode", default="pinv")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated s for (b), (c)")
    parser.add_argument("--samples", type=int, default=2000, help="ping-pong round trips")
    parser.add_argument("--rate", type=float, default=1000.0, help="ping rate [Hz]")
    parser.add_argument(
        "--cpus", metavar="PLANT,ALLOCATOR", help="pin this process and the spawned one"
    )
    args = parser.parse_args(argv)
    from allocator.service.process_tuning import tune_process
    from bench.bench_realtime import parse_cpus

    cpus = parse_cpus(parser, args.cpus)
    other = None if cpus is None else cpus[1]
    size = frame_payload_size()
    affinity = os.sched_getaffinity(0)
    try:
        tune_process(None if cpus is None else cpus[0])
        rtt = ping_pong(args.samples, args.rate, size, cpu=other)
        rtt_callback = ping_pong(args.samples, args.rate, size, cpu=other, ping_channel=False)
        run = lockstep_zenoh(args.config, args.mode, args.duration, cpu=other)
        bare = lockstep_zenoh(args.config, args.mode, args.duration, cpu=other, record_state=False)
    finally:
        os.sched_setaffinity(0, affinity)
    inproc = lockstep_inproc(args.config, args.mode, args.duration)
    zen = run["period"]

    def us(values, q) -> float:
        return 1e6 * float(np.percentile(values, q))

    def row(what: str, values: np.ndarray) -> None:
        print(
            f"| {what} | {us(values, 50):.0f} | {us(values, 99):.0f} | {1e6 * values.mean():.0f} |"
        )

    ping = us(rtt, 50)
    overhead_median = us(zen, 50) - us(inproc, 50)
    overhead_mean = 1e6 * (zen.mean() - inproc.mean())
    import importlib.metadata

    print(
        f"# Zenoh {importlib.metadata.version('eclipse-zenoh')}, Python "
        f"{platform.python_version()}, {platform.machine()}; payload {size} B; "
        f"ping-pong {args.samples} samples at {args.rate:g} Hz; lockstep {args.mode}, "
        f"{args.duration:g} s simulated ({len(zen)} periods); CPUs (plant, allocator) "
        f"{cpus or 'not pinned'}; load average {os.getloadavg()[0]:.2f} at the end"
    )
    print("| quantity | median [us] | p99 [us] | mean [us] |")
    print("|---|---:|---:|---:|")
    row("(a) Zenoh ping-pong round trip", rtt)
    row("(a') the same, the ping side receiving through a callback and a queue", rtt_callback)
    row(f"(b) lockstep step over Zenoh ({1 / zen.mean():.0f} steps/s)", zen)
    row(
        f"(b') the same, nobody subscribing to the allocator's state ({1 / bare['period'].mean():.0f}"
        " steps/s)",
        bare["period"],
    )
    row(f"(c) same step in process ({1 / inproc.mean():.0f} steps/s)", inproc)
    row("(b1) plant: frame published -> the command answering it decoded", run["round_trip"])
    row("(b2) allocator: frame taken from its inbox -> command published", run["latency"])
    row("(b3) of which the controller step", run["compute"])
    row("(b2) - (b3) allocator's message handling", run["latency"] - run["compute"])
    row("(b4) plant: the command decoded", run["decode"])
    row("(b5) plant: step (drivers, DART)", run["step"])
    row("(b6) plant: the next frame encoded and published", run["frame_out"])
    row("(b7) plant: the truth read, encoded and published (after the frame)", run["truth_out"])
    print(f"| overhead per step (b) - (c) | {overhead_median:.0f} | | {overhead_mean:.0f} |")
    print(
        f"| overhead / ping-pong median (target <= 1.5) | {overhead_median / ping:.2f} | | "
        f"{overhead_mean / ping:.2f} |"
    )
    print(
        f"| overhead / (a') median | {overhead_median / us(rtt_callback, 50):.2f} | | "
        f"{overhead_mean / (1e6 * rtt_callback.mean()):.2f} |"
    )
    bare_median = us(bare["period"], 50) - us(inproc, 50)
    bare_mean = 1e6 * (bare["period"].mean() - inproc.mean())
    print(
        f"| overhead (b') - (c) / ping-pong median, no state stream | {bare_median / ping:.2f} | | "
        f"{bare_mean / ping:.2f} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
