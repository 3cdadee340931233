"""The allocator node: the controller of one vehicle served over Zenoh.

::

    pcv serve CONFIG [--vehicle ID] [--mode MODE] [--listen tcp/127.0.0.1:PORT]
                     [--connect tcp/127.0.0.1:PORT] [--cpu N] [--realtime]

Under ``pcv/<vehicle>/`` (:mod:`allocator.wire.keys`) the node subscribes to
``encoders`` (:class:`~allocator.wire.codec.EncoderFrame`) and ``trajectory``
(:class:`~allocator.wire.codec.TrajectoryUpdate`), answers each frame with a
``torques`` command carrying the frame's seq and stamp, publishes the frames' states on
``state`` (:class:`~allocator.wire.values.AllocatorStates`, ``[service] state_batch`` per
message; fewer when no frame was answered for :data:`STATE_PAUSE`, before a mode switch
and when the node stops: every answered frame's state is sent, in order), serves
the queryables ``mode`` (mode, solver and gain changes, in effect from the next
period) and ``health`` (:mod:`allocator.service.health`), and declares the liveliness token
``alive/allocator``.

A message that does not decode (``MessageError``), names another vehicle, or whose
seq is not above the last answered one (duplicate, stale, out of order) is
rejected: logged with its reason, counted in :attr:`AllocatorNode.health`, never
acted on. The rules, restarts included, are :class:`~allocator.service.frame_rules.FrameHandler`'s
(docs/service.md, "What the allocator node does").

The control loop comes first (issue 14): encoder frames wait in a bounded inbox of
their own (:data:`FRAME_INBOX` frames, a Zenoh FIFO channel: when it is full, Zenoh
waits before it delivers more, so a flood slows its sender down and nothing is
dropped unseen), which the loop (:meth:`AllocatorNode.run`) reads directly, without a
Python thread in between. Each time it wakes it takes every frame waiting (at most
:data:`FRAME_INBOX`), rejects before decoding what the first bytes already tell (a
payload over the frame size limit; another vehicle's id,
:func:`~allocator.wire.header.frame_vehicle`), and passes at most
:data:`FRAME_BUDGET` frames to the frame rules, first those that follow on from the
last answered frame (newer, seq step agreeing with stamp step, read from the header),
then the rest, each newest first by seq: the newest frame wins, the others are
counted (``"encoders: over the input budget"``). A flood costs the loop a few
microseconds per frame, and a frame waits behind at most one inbox of them.
Trajectory updates, mode requests and the plant's token go through a bounded inbox of
their own (:data:`INPUT_INBOX`, in arrival order, served by a second thread); what
they change takes a lock the loop holds while it handles a frame, so it takes effect
between two frames. Health queries are answered on a thread of their own, whatever
the loop and the inputs are doing (during a flood too). SIGINT or SIGTERM stops the loop; the
node then undeclares everything and closes its session.

This module never imports ``pcv_sim`` (the plant side) or dartpy.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import queue
import signal
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np

from allocator import wire
from allocator.control.modes import ControllerMode
from allocator.control.settings import ControllerSettings
from allocator.errors import MessageError, PcvError
from allocator.service.frame_rules import FrameHandler
from allocator.service.health import CounterKind, Health
from allocator.service.node_config import NodeConfig
from allocator.service.process_tuning import freeze_gc, tune_process
from allocator.service.spin import Spin
from allocator.service.zenoh_config import open_session
from allocator.wire import MessageKind
from allocator.wire.codec import MAX_PAYLOAD_BYTES
from allocator.wire.header import frame_header, frame_vehicle
from allocator.wire.keys import vehicle_keys

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("pcv.node")

POLL_INTERVAL = 0.1  # [s] how often the loop's watcher checks for a stop
#: frames the encoder inbox holds (when it is full, Zenoh waits before delivering more);
#: also the most frames one wake-up of the loop looks at
FRAME_INBOX = 256
#: frames of one wake-up that go through the frame rules (node docstring: which); the others
#: are counted (``"encoders: over the input budget"``) and dropped
FRAME_BUDGET = 16
#: trajectory updates, mode queries and plant token events waiting (beyond: dropped, counted)
INPUT_INBOX = 64
#: [s] after answering, the loop polls its frame inbox this long before it blocks in it
#: (``pcv serve --spin``; 0: block at once): the next frame of a 1 kHz plant then finds the
#: loop running, on a core that ran nothing else meanwhile, instead of waking it (a wake-up
#: costs a scheduler round and cold caches: docs/performance.md, "The message path in
#: C++ and the spin"). Bounded: with no frames the loop blocks after this long. Between
#: two polls the loop yields the CPU (:class:`~allocator.service.spin.Spin`: a Zenoh thread
#: of this process, the one bringing the frame, then runs at once), and while another
#: process contends for the CPU the loop blocks at once instead (the spin backs off).
FRAME_SPIN = 0.002
#: [s] the states not yet sent go out in a partial batch once no frame was answered for
#: this long (checked by the inputs' thread, at least every :data:`POLL_INTERVAL`): a
#: paused or stopped plant's last states arrive within about 0.1 s
STATE_PAUSE = 0.02


class AllocatorNode:
    """The allocator node on an open Zenoh session.

    Declares its subscribers, publishers, queryables and liveliness token on
    construction; :meth:`run` is the main loop; :meth:`close` undeclares all. What
    it does with each input is :class:`~allocator.service.frame_rules.FrameHandler`'s.

    Attributes:
        answered: frames answered with a command.
        handler: the decisions (mode, settings, controller, trajectory, last seq).
        health: counters: rejections by ``"<what>: <reason>"`` (``"encoders:
            duplicate seq"``, ...), fallbacks by status, deadlines, restarts.
        spin: the loop's wait for frames (:meth:`run`), with its ``backoffs``.
    """

    def __init__(self, session: zenoh.Session, config: NodeConfig) -> None:
        import zenoh

        self.config = config
        self.keys = vehicle_keys(config.vehicle_id)
        self.answered = 0
        self.spin = Spin(FRAME_SPIN)
        self.health = Health("allocator", config.vehicle_id, log)
        self.handler = FrameHandler(config, self.health)
        self._last_receipt: float | None = None
        self._torque_max = config.vehicle.torque_max
        vehicle = config.vehicle_id.encode()
        self._vehicle = vehicle
        self._frame_start = b"\x0a" + bytes([len(vehicle)]) + vehicle  # how its frames begin
        self._max_frame = MAX_PAYLOAD_BYTES[MessageKind.ENCODER_FRAME]
        # the handler's state is the loop's and the input threads': one at a time
        self._lock = threading.Lock()
        block = zenoh.CongestionControl.BLOCK
        self._declarations = contextlib.ExitStack()  # undeclared in reverse order by close()
        declare = self._declarations.enter_context
        self._frame_subscriber = session.declare_subscriber(
            self.keys.encoders, zenoh.handlers.FifoChannel(FRAME_INBOX)
        )
        self._inbox = self._frame_subscriber.handler
        self._inbox_closed, self._inbox_lock = False, threading.Lock()
        self._declarations.callback(self._close_inbox)
        # trajectory, mode and the plant's token: one bounded inbox, in arrival order (a
        # client's trajectory, then its mode query, are applied in that order); the
        # callbacks run on Zenoh's receiving thread and only enqueue
        self._inputs: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=INPUT_INBOX)
        declare(session.declare_subscriber(self.keys.trajectory, self._enqueue("trajectory")))
        declare(session.declare_queryable(self.keys.mode, self._enqueue("mode")))
        declare(
            session.liveliness().declare_subscriber(self.keys.alive_plant, self._enqueue("plant"))
        )
        # health on a thread of its own (Zenoh's callback thread): it answers whatever
        # the loop and the other inputs are doing
        declare(
            session.declare_queryable(
                self.keys.health, self._guard("health", self._on_health_query)
            )
        )
        self._torques = declare(
            session.declare_publisher(self.keys.torques, congestion_control=block, express=True)
        )
        self._state = declare(session.declare_publisher(self.keys.state, congestion_control=block))
        # the encoded states not yet sent (``[service] state_batch`` per message) and when
        # the newest was added (perf_counter [s]); the loop's and the inputs' thread's
        self._batch: list[bytes] = []
        self._batch_size = config.state_batch
        self._batch_added = 0.0
        declare(session.liveliness().declare_token(self.keys.alive_allocator))
        log.info(
            "allocator node %s: mode %s, solver %s, period %g s",
            config.vehicle_id,
            config.mode,
            config.settings.solver,
            config.period,
        )

    @property
    def mode(self) -> ControllerMode:
        return self.handler.mode

    @property
    def settings(self) -> ControllerSettings:
        return self.handler.settings

    def _enqueue(self, kind: str) -> zenoh.handlers.Callback[Any]:
        """A callback that puts the sample or query in the inputs' inbox; when it is full,
        the item is counted (``"<kind>: inbox full, dropped"``) and dropped (a dropped
        query completes its ``get`` without a reply)."""
        import zenoh

        inputs, count, counted = self._inputs, self.health.count, CounterKind(kind)

        def callback(item: Any) -> None:  # on Zenoh's receiving thread: enqueue only
            try:
                inputs.put_nowait((kind, item))
            except queue.Full:
                count(counted, "inbox full, dropped", f"{INPUT_INBOX} waiting")

        return zenoh.handlers.Callback(callback, indirect=False)

    def _guard(self, kind: str, handle: Callable[[Any], None]) -> Callable[[Any], None]:
        """``handle`` as a Zenoh callback: an unexpected error is logged and counted, and
        the node goes on (a last line: one input must not stop the node)."""

        def callback(item: Any) -> None:
            try:
                handle(item)
            except Exception as exc:
                self._internal_error(kind, exc)

        return callback

    def _internal_error(self, kind: str, exc: Exception) -> None:
        log.exception("internal error on %s", kind)
        self.health.count(
            CounterKind.INTERNAL, f"{type(exc).__name__} on {kind}", exc, logging.ERROR
        )

    # ------------------------------------------------------------ control loop

    def run(
        self, stop: threading.Event, max_frames: int | None = None, spin: float | None = None
    ) -> None:
        """Serve until ``stop`` is set (or ``max_frames`` frames are answered).

        The loop polls the frame inbox for ``spin`` [s] (default :data:`FRAME_SPIN`; not
        while its CPU is contended: :attr:`spin`, a :class:`~allocator.service.spin.Spin`),
        then blocks in it; a second thread serves the other inputs (:meth:`_serve_inputs`) and
        closes the frame inbox when ``stop`` is set (within :data:`POLL_INTERVAL`), which
        ends the loop's wait."""
        import zenoh

        done = threading.Event()
        inputs = threading.Thread(
            target=self._serve_inputs, args=(stop, done), name="pcv-node-inputs", daemon=True
        )
        inputs.start()
        inbox = self._inbox
        self.spin = waiting = Spin(FRAME_SPIN if spin is None else spin)
        try:
            while not stop.is_set() and (max_frames is None or self.answered < max_frames):
                try:
                    sample = inbox.try_recv()
                    if sample is None:
                        sample = waiting.poll(inbox.try_recv, math.inf)
                    samples = [inbox.recv() if sample is None else sample]
                    while len(samples) < FRAME_INBOX and (sample := inbox.try_recv()) is not None:
                        samples.append(sample)
                except zenoh.ZError:  # the inbox was closed
                    break
                self._on_samples(samples)
        finally:
            done.set()
            inputs.join()
            with self._lock:
                self._flush_states()

    def _flush_states(self) -> None:
        """Send the states not yet sent, in one ``AllocatorStates`` (the caller holds
        the lock; nothing if there are none)."""
        if self._batch:
            self._state.put(wire.join_states(self._batch))
            self._batch.clear()

    def _flush_paused(self) -> None:
        """On the inputs' thread: send a partial batch if no frame was answered for
        :data:`STATE_PAUSE` (the plant paused or stopped)."""
        if self._batch and time.perf_counter() - self._batch_added >= STATE_PAUSE:
            with self._lock:
                if self._batch and time.perf_counter() - self._batch_added >= STATE_PAUSE:
                    self._flush_states()

    def _serve_inputs(self, stop: threading.Event, done: threading.Event) -> None:
        """Trajectory updates, mode queries and the plant's token, in arrival order, until
        the loop is done; on ``stop``, close the frame inbox."""
        handlers: dict[str, Callable[[Any], None]] = {
            "trajectory": self._on_trajectory,
            "mode": self._on_mode_query,
            "plant": self._on_plant_liveliness,
        }
        while not done.is_set():
            if stop.is_set():
                self._close_inbox()
                return
            self._flush_paused()
            try:
                kind, item = self._inputs.get(timeout=POLL_INTERVAL)
            except queue.Empty:
                continue
            try:
                handlers[kind](item)
            except Exception as exc:
                self._internal_error(kind, exc)
            del item  # a query completes its get once dropped

    def _close_inbox(self) -> None:
        """Undeclare the frame subscriber: a wait in the inbox ends (idempotent)."""
        import zenoh

        with self._inbox_lock:
            if not self._inbox_closed:
                self._inbox_closed = True
                with contextlib.suppress(zenoh.ZError):
                    self._frame_subscriber.undeclare()

    def _on_samples(self, samples: list) -> None:
        """The frames of one wake-up of the loop (module docstring): rejections before
        decoding, then at most :data:`FRAME_BUDGET` frames (:func:`_budget_order`) through
        :meth:`_on_frames`."""
        received = time.perf_counter()
        count = self.health.count
        start, own, limit = self._frame_start, self._vehicle, self._max_frame
        payloads = []
        for sample in samples:
            zbytes = sample.payload
            size = len(zbytes)
            if size > limit:  # before copying it
                count(
                    CounterKind.ENCODERS,
                    "bad message",
                    f"encoder_frame: payload of {size} bytes, at most {limit}",
                )
                continue
            payload = zbytes.to_bytes()
            if not payload.startswith(start):
                vehicle = frame_vehicle(payload)
                if vehicle is not None and vehicle != own:
                    shown = vehicle.decode("utf-8", "replace")
                    count(CounterKind.ENCODERS, "another vehicle", shown)
                    continue
            payloads.append(payload)
        if len(payloads) > FRAME_BUDGET:
            with self._lock:
                follows_on = self.handler.follows_on
            payloads.sort(key=functools.partial(_budget_order, follows_on))
            count(
                CounterKind.ENCODERS,
                "over the input budget",
                f"{len(payloads) - FRAME_BUDGET} of {len(payloads)} frames, the newest "
                f"{FRAME_BUDGET} taken",
                times=len(payloads) - FRAME_BUDGET,
            )
            del payloads[FRAME_BUDGET:]
        frames = []
        decoded: dict[bytes, wire.EncoderFrame | MessageError] = {}  # copies decoded once
        for payload in payloads:
            value = decoded.get(payload)
            if value is None:
                try:
                    value = wire.decode(MessageKind.ENCODER_FRAME, payload)
                except MessageError as exc:
                    value = exc
                decoded[payload] = value
            if isinstance(value, MessageError):
                count(CounterKind.ENCODERS, "bad message", value)
            else:
                frames.append((value, received))
        if not frames:
            return
        with self._lock:
            if len(frames) == 1:
                self._guarded_frame(*frames[0])
            else:
                self._on_frames(frames)

    def _guarded_frame(self, frame: wire.EncoderFrame, received: float) -> None:
        try:
            self._on_frame(frame, received)
        except Exception as exc:
            self._internal_error("encoders", exc)

    def _on_frames(self, run: list) -> None:
        """Frames that arrived together: of those in sequence, the newest the handler
        takes is answered and the others are counted as superseded (the node fell
        behind); the rest (stale, jumps to confirm) go through the handler in seq
        order."""
        handler = self.handler
        in_sequence = sorted(
            (item for item in run if handler.in_sequence(item[0])),
            key=lambda item: item[0].seq,
            reverse=True,
        )
        answered, seen = None, set()
        for frame, received in in_sequence:
            if answered is None:
                before = self.answered
                self._guarded_frame(frame, received)
                if self.answered > before:
                    answered = frame.seq
            else:
                handler.skip(frame, answered, repeated=frame.seq in seen)
            seen.add(frame.seq)
        taken = {id(item) for item in in_sequence}
        for frame, received in sorted(
            (item for item in run if id(item) not in taken), key=lambda item: item[0].seq
        ):
            self._guarded_frame(frame, received)

    # ------------------------------------------------------------ handlers

    def _on_frame(self, frame: wire.EncoderFrame, received: float) -> None:
        """The frame rules and the controller; the command first, then the state."""
        out = self.handler.frame(frame)
        if out is None:
            return
        torques = out.torques
        if not (np.abs(torques) <= self._torque_max).all():  # false for NaN too
            # never happens by construction (tests/allocation/test_safety.py); a last line anyway
            self.health.count(
                CounterKind.INTERNAL, "unsafe torques, zeros sent", torques, logging.ERROR
            )
            out = out._replace(torques=np.zeros_like(torques))
        vehicle, mode = self.config.vehicle_id, self.handler.mode
        self._torques.put(
            wire.encode(
                MessageKind.TORQUE_COMMAND,
                wire.TorqueCommand.from_period(vehicle, frame.seq, frame.stamp, mode, out),
            )
        )
        latency = time.perf_counter() - received
        self.spin.yield_cpu()  # the command goes out before the state is built
        self.answered += 1
        interval = 0.0 if self._last_receipt is None else received - self._last_receipt
        self._last_receipt = received
        # zenoh's stub types matching_status as bool; it is a MatchingStatus (.matching)
        if not self._state.matching_status.matching:  # type: ignore[attr-defined]
            return  # nobody subscribes to the state: nothing to encode (it would go nowhere)
        self._batch.append(
            wire.encode(
                MessageKind.ALLOCATOR_STATE,
                wire.AllocatorState.from_period(
                    vehicle,
                    frame.seq,
                    frame.stamp,
                    mode,
                    self.handler.settings.solver,
                    out,
                    wire.PeriodTimings(self.handler.compute, latency, max(0.0, interval)),
                ),
            )
        )
        self._batch_added = time.perf_counter()
        if len(self._batch) >= self._batch_size:
            self._flush_states()

    # ------------------------------------------------------------ the other inputs
    # On the inputs' thread (health: on Zenoh's callback thread); what changes the
    # handler's state takes the lock it shares with the control loop.

    def _on_trajectory(self, sample: zenoh.Sample) -> None:
        try:
            update = wire.decode(MessageKind.TRAJECTORY, sample.payload.to_bytes())
        except MessageError as exc:
            self.health.count(CounterKind.TRAJECTORY, "bad message", exc)
            return
        with self._lock:
            self.handler.trajectory_update(update)

    def _on_plant_liveliness(self, sample: zenoh.Sample) -> None:
        import zenoh

        with self._lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.handler.plant_lost()
            else:
                self.handler.plant_seen()

    def _on_health_query(self, query: zenoh.Query) -> None:
        import json

        report = self.health.report(
            answered=self.answered,
            mode=self.mode,
            solver=self.settings.solver,
            last_seq=self.handler.last_seq,
        )
        with query:  # the get completes when the query is finalized
            query.reply(self.keys.health, json.dumps(report))

    def _on_mode_query(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload
            request = (
                wire.ModeRequest()
                if payload is None
                else wire.decode(MessageKind.MODE_REQUEST, payload.to_bytes())
            )
        except MessageError as exc:
            self.health.count(CounterKind.MODE, "bad message", exc)
            self._reply(query, False, str(exc))
            return
        if request == wire.ModeRequest():
            self._reply(query, True, "")
            return
        try:
            with self._lock:
                self._flush_states()  # the old settings' states out before the reply
                self.handler.switch(request)
        except PcvError as exc:
            self.health.count(CounterKind.MODE, "request refused", exc)
            self._reply(query, False, str(exc))
            return
        gains = self.settings.gains
        log.info(
            "mode %s, solver %s, gains kp %s kd %s from the next period",
            self.mode,
            self.settings.solver,
            [float(v) for v in gains.kp],
            [float(v) for v in gains.kd],
        )
        self._reply(query, True, "")

    def _reply(self, query: zenoh.Query, accepted: bool, reason: str) -> None:
        reply = wire.ModeReply(
            accepted, reason, self.mode, self.settings.solver, self.settings.gains
        )
        with query:  # the get completes when the query is finalized
            query.reply(self.keys.mode, wire.encode(MessageKind.MODE_REPLY, reply))

    def close(self) -> None:
        """Undeclare the token, publishers, subscribers and queryables (idempotent); the
        frame inbox first (a full inbox holds Zenoh's receiving thread); the states not
        yet sent go out before."""
        import zenoh

        self._close_inbox()
        with self._lock, contextlib.suppress(zenoh.ZError):
            self._flush_states()
        self._declarations.close()
        log.info(
            "allocator node %s stopped: %d frame(s) answered; counts: %s",
            self.config.vehicle_id,
            self.answered,
            self.health.summary(),
        )


def _budget_order(follows_on: Callable[[int, float], bool], payload: bytes) -> tuple[int, int]:
    """Sort key of the input budget: first the frames the rules would take at once
    (``follows_on``: newer than the last answered, seq step agreeing with stamp step),
    then the others, each newest first by seq; frames without a readable header last."""
    header = frame_header(payload)
    if header is None:
        return (2, 0)
    return (0 if follows_on(header.seq, header.stamp) else 1, -header.seq)


def serve(
    config: NodeConfig,
    zenoh_config: zenoh.Config,
    stop: threading.Event | None = None,
    max_frames: int | None = None,
    *,
    cpu: int | None = None,
    realtime: bool = False,
    spin: float | None = None,
) -> AllocatorNode:
    """Open a session, run the node until ``stop`` is set, then undeclare and close.

    ``cpu``, ``realtime``: ``pcv serve --cpu N --realtime``
    (:func:`~allocator.service.process_tuning.tune_process`, before the session opens);
    ``spin``: ``--spin S`` (:meth:`AllocatorNode.run`).
    The start-up heap is frozen out of the garbage collector's reach before the loop
    (:func:`~allocator.service.process_tuning.freeze_gc`).

    Returns the (closed) node, for its counters.
    """
    stop = stop or threading.Event()
    tune_process(cpu, realtime)
    with open_session(zenoh_config) as session:
        node = AllocatorNode(session, config)
        freeze_gc()
        try:
            node.run(stop, max_frames, spin)
        finally:
            node.close()
    return node


def stop_on_signals(stop: threading.Event) -> None:
    """Set ``stop`` on SIGINT and SIGTERM (main thread only)."""

    def handler(signum: int, _frame: FrameType | None) -> None:
        log.info("%s: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
