"""The service's cost over Zenoh, in one run: ping-pong, lockstep step, in-process step.

::

    python -m bench.bench_zenoh [--config configs/paper.toml] [--mode pinv]
                                [--duration 3] [--samples 2000] [--rate 1000]

(a) a bare Zenoh ping-pong between this process and a spawned echo process on a free
    loopback port: a payload of an encoder frame's encoded size, paced at ``--rate``,
    ``--samples`` round trips after a warm-up. Each side receives the way its node
    does: the echo as the allocator node (its loop blocked in a FIFO channel's
    ``recv()``), this side as the plant node (callback -> ``queue.Queue`` -> main
    thread); both publish with congestion control BLOCK, express.
(b) the lockstep step over Zenoh: an allocator node (``pcv serve``'s code) in a spawned
    process, the plant node (``pcv plant --clock lockstep``'s code) here, ``--duration``
    simulated seconds of ``--mode``; one sample per period, from one frame published to
    the next (wait for the command, plant step, truth, publish): steps - 1 samples.
    The allocator's split rows (b2, b3) are its states' timings: (b2) from the frame taken
    out of its inbox to the command published.
(c) the same controller + plant loop in this process (as ``sim.experiment.run_mode``):
    ``Controller.step``, ``plant.step``, ``plant.truth`` per period.

Prints a markdown table; the per-step overhead is (b) - (c), as a ratio to the
ping-pong median (issue 4's target: <= 1.5x). Every session is loopback-only
(``allocator.service.zenoh_config.loopback_config``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import multiprocessing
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


def _echo(listen: str, stop) -> None:
    """The pong process: echo every ping as the allocator node receives its frames (FIFO
    channel -> the main thread's ``recv()``; a watcher closes it on ``stop``)."""
    import zenoh

    from allocator.service.node import FRAME_INBOX
    from allocator.service.zenoh_config import loopback_config

    with zenoh.open(loopback_config(listen=[listen])) as session:
        sub = session.declare_subscriber(PING, zenoh.handlers.FifoChannel(FRAME_INBOX))
        inbox = sub.handler
        pub = session.declare_publisher(
            PONG, congestion_control=zenoh.CongestionControl.BLOCK, express=True
        )
        watcher = threading.Thread(target=lambda: stop.wait() and sub.undeclare(), daemon=True)
        watcher.start()
        while True:
            try:
                payload = inbox.recv().payload.to_bytes()
            except zenoh.ZError:  # closed: stopped
                break
            pub.put(payload)
        watcher.join()
        pub.undeclare()


def ping_pong(samples: int, rate: float, size: int) -> np.ndarray:
    """Round-trip times [s] of ``samples`` paced pings to a spawned echo process."""
    import zenoh

    from allocator.service.zenoh_config import endpoint, free_port, loopback_config

    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop = context.Event()
    echo = context.Process(target=_echo, args=(where, stop), name="pong")
    echo.start()
    inbox: queue.Queue = queue.Queue()
    rtts = np.empty(samples)
    payload = bytes(size)
    period = 1.0 / rate
    try:
        with zenoh.open(loopback_config(connect=[where])) as session:
            sub = session.declare_subscriber(PONG, lambda s: inbox.put(s.payload.to_bytes()))
            pub = session.declare_publisher(
                PING, congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            deadline = time.monotonic() + 30.0
            while True:  # until the echo answers (its subscriber and ours are known)
                if time.monotonic() > deadline:
                    raise RuntimeError("the echo process did not answer within 30 s")
                pub.put(payload)
                try:
                    inbox.get(timeout=0.2)
                    break
                except queue.Empty:
                    continue
            while not inbox.empty():
                inbox.get_nowait()
            next_send = time.perf_counter()
            for i in range(-WARMUP, samples):
                while (left := next_send - time.perf_counter()) > 0:
                    time.sleep(left)
                start = time.perf_counter()
                pub.put(payload)
                inbox.get(timeout=10.0)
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


def lockstep_zenoh(config: str, mode: str, duration: float, vehicle: str = "bench-1"):
    """A lockstep run over Zenoh (allocator spawned, plant here): per-period wall
    times [s] from one published frame to the next, the allocator's time from a
    frame's receipt (its Zenoh callback) to its command published and its controller
    step [s] (from the states' timings), and the plant's time from a frame published
    to the command answering it dequeued [s]."""
    import zenoh

    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from sim.experiment import load_experiment
    from sim.plant_node import PlantNode, _steps
    from sim.zenoh_run import _zenoh_allocator_process

    experiment = dataclasses.replace(load_experiment(config), duration=duration)
    steps = _steps(experiment)
    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop_allocator = context.Event()
    allocator = context.Process(
        target=_zenoh_allocator_process,
        name="allocator",
        args=(config, mode, vehicle, where, stop_allocator, logging.WARNING),
    )
    allocator.start()
    marks = np.empty(steps)
    sent = np.empty(steps)  # frame k published
    answered = np.empty(steps)  # command answering frame k dequeued by the plant
    try:
        with zenoh.open(loopback_config(connect=[where])) as session:
            node = PlantNode(session, experiment, vehicle, record_state=True)
            wait = node._command_for

            def command_for(seq, stop, timeout):
                sent[seq] = node.frame_sent
                command = wait(seq, stop, timeout)
                answered[seq] = time.perf_counter()
                return command

            node._command_for = command_for

            def on_step(k, _command, _truth) -> None:
                marks[k] = time.perf_counter()  # frame k + 1 and its truth just published

            try:
                node.run_lockstep(steps, threading.Event(), on_step)
                states = node.states(steps, threading.Event())
            finally:
                node.close()
    finally:
        stop_allocator.set()
        allocator.join(10.0)
        if allocator.is_alive():
            allocator.terminate()
            allocator.join(5.0)
    timings = [states[k].timings for k in range(1, steps) if k in states]
    return (
        np.diff(marks),
        np.array([t.latency for t in timings]),
        np.array([t.compute for t in timings]),
        (answered - sent)[1:],
    )


def lockstep_inproc(config: str, mode: str, duration: float) -> np.ndarray:
    """Per-period wall times [s] of the same loop in this process (``run_mode``'s
    loop body: controller step, plant step, truth, next reference; logging excluded)."""
    from sim.experiment import load_experiment, run_mode

    experiment = dataclasses.replace(load_experiment(config), duration=duration)
    return run_mode(experiment, mode).step_time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    parser.add_argument("--mode", default="pinv")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated s for (b), (c)")
    parser.add_argument("--samples", type=int, default=2000, help="ping-pong round trips")
    parser.add_argument("--rate", type=float, default=1000.0, help="ping rate [Hz]")
    args = parser.parse_args(argv)

    size = frame_payload_size()
    rtt = ping_pong(args.samples, args.rate, size)
    zen, latency, compute, round_trip = lockstep_zenoh(args.config, args.mode, args.duration)
    inproc = lockstep_inproc(args.config, args.mode, args.duration)

    def us(values, q) -> float:
        return 1e6 * float(np.percentile(values, q))

    ping = us(rtt, 50)
    overhead_median = us(zen, 50) - us(inproc, 50)
    overhead_mean = 1e6 * (zen.mean() - inproc.mean())
    import importlib.metadata

    print(
        f"# Zenoh {importlib.metadata.version('eclipse-zenoh')}, Python "
        f"{platform.python_version()}, {platform.machine()}; payload {size} B; "
        f"ping-pong {args.samples} samples at {args.rate:g} Hz; lockstep {args.mode}, "
        f"{args.duration:g} s simulated ({len(zen)} periods)"
    )
    print("| quantity | median [us] | p99 [us] | mean [us] |")
    print("|---|---:|---:|---:|")
    print(
        f"| (a) Zenoh ping-pong round trip | {ping:.0f} | {us(rtt, 99):.0f} | "
        f"{1e6 * rtt.mean():.0f} |"
    )
    print(
        f"| (b) lockstep step over Zenoh ({1 / zen.mean():.0f} steps/s) | {us(zen, 50):.0f} | "
        f"{us(zen, 99):.0f} | {1e6 * zen.mean():.0f} |"
    )
    print(
        f"| (c) same step in process ({1 / inproc.mean():.0f} steps/s) | {us(inproc, 50):.0f} | "
        f"{us(inproc, 99):.0f} | {1e6 * inproc.mean():.0f} |"
    )
    print(
        f"| (b1) plant: frame published -> the command answering it dequeued | "
        f"{us(round_trip, 50):.0f} | {us(round_trip, 99):.0f} | {1e6 * round_trip.mean():.0f} |"
    )
    print(
        f"| (b2) allocator: frame taken from its inbox -> command published | "
        f"{us(latency, 50):.0f} | "
        f"{us(latency, 99):.0f} | {1e6 * latency.mean():.0f} |"
    )
    print(
        f"| (b3) of which the controller step | {us(compute, 50):.0f} | {us(compute, 99):.0f} | "
        f"{1e6 * compute.mean():.0f} |"
    )
    print(f"| overhead per step (b) - (c) | {overhead_median:.0f} | | {overhead_mean:.0f} |")
    print(
        f"| overhead / ping-pong median (target <= 1.5) | {overhead_median / ping:.2f} | | "
        f"{overhead_mean / ping:.2f} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
