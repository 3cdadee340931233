"""The allocator node: the controller of one vehicle served over Zenoh.

::

    pcv serve CONFIG [--vehicle ID] [--mode MODE] [--listen tcp/127.0.0.1:PORT]
                     [--connect tcp/127.0.0.1:PORT]

Under ``pcv/<vehicle>/`` (:mod:`allocator.wire.keys`) the node subscribes to
``encoders`` (:class:`~allocator.wire.codec.EncoderFrame`) and ``trajectory``
(:class:`~allocator.wire.codec.TrajectoryUpdate`), answers each frame with a
``torques`` command carrying the frame's seq and stamp, publishes ``state``, serves
the queryables ``mode`` (mode, solver and gain changes, in effect from the next
period) and ``health`` (:mod:`allocator.service.health`), and declares the liveliness token
``alive/allocator``.

A message that does not decode (``MessageError``), names another vehicle, or whose
seq is not above the last answered one (duplicate, stale, out of order) is
rejected: logged with its reason, counted in :attr:`AllocatorNode.health`, never
acted on. The rules, restarts included, are :class:`~allocator.service.frame_rules.FrameHandler`'s
(docs/service.md, "What the allocator node does").

Zenoh callbacks only put the sample or query into a queue; the main loop decodes,
steps the controller and publishes. SIGINT or SIGTERM stops the loop; the node then
undeclares everything and closes its session.

This module never imports ``sim`` (the plant side) or dartpy.
"""

from __future__ import annotations

import contextlib
import logging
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
from allocator.service.zenoh_config import open_session
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("pcv.node")

POLL_INTERVAL = 0.1  # [s] longest wait of the main loop before it checks for a stop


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
    """

    def __init__(self, session: zenoh.Session, config: NodeConfig) -> None:
        import zenoh

        self.config = config
        self.keys = vehicle_keys(config.vehicle_id)
        self.answered = 0
        self.health = Health("allocator", config.vehicle_id, log)
        self.handler = FrameHandler(config, self.health)
        self._last_receipt: float | None = None
        # queue.Queue, not SimpleQueue: a SIGINT during SimpleQueue.get(timeout) left
        # the main loop stuck now and then (tests/service/test_node.py, ~1 run in 5)
        self._inbox: queue.Queue[tuple[str, Any, float]] = queue.Queue()
        block = zenoh.CongestionControl.BLOCK
        self._declarations = contextlib.ExitStack()  # undeclared in reverse order by close()
        declare = self._declarations.enter_context
        declare(session.declare_subscriber(self.keys.encoders, self._enqueue("encoders")))
        declare(session.declare_subscriber(self.keys.trajectory, self._enqueue("trajectory")))
        declare(session.declare_queryable(self.keys.mode, self._enqueue("mode")))
        declare(session.declare_queryable(self.keys.health, self._enqueue("health")))
        declare(
            session.liveliness().declare_subscriber(self.keys.alive_plant, self._enqueue("plant"))
        )
        self._torques = declare(
            session.declare_publisher(self.keys.torques, congestion_control=block, express=True)
        )
        self._state = declare(session.declare_publisher(self.keys.state, congestion_control=block))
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

    def _enqueue(self, kind: str) -> Callable[[Any], None]:
        inbox = self._inbox

        def callback(item: Any) -> None:  # on a Zenoh thread: enqueue only
            inbox.put((kind, item, time.perf_counter()))

        return callback

    # ------------------------------------------------------------ main loop

    def run(self, stop: threading.Event, max_frames: int | None = None) -> None:
        """Serve until ``stop`` is set (or ``max_frames`` frames are answered)."""
        while not stop.is_set() and (max_frames is None or self.answered < max_frames):
            try:
                batch = [self._inbox.get(timeout=POLL_INTERVAL)]
            except queue.Empty:
                continue
            while True:
                try:
                    batch.append(self._inbox.get_nowait())
                except queue.Empty:
                    break
            self._handle(batch)

    def _handle(self, batch: list) -> None:
        """Handle a batch in arrival order; consecutive frames together
        (:meth:`_on_frames`: of several in sequence only the newest is answered)."""
        decoded = []
        for kind, item, received in batch:
            if kind in ("mode", "health", "plant"):
                decoded.append((kind, item, received))
                continue
            try:
                message = (
                    MessageKind.ENCODER_FRAME if kind == "encoders" else MessageKind.TRAJECTORY
                )
                value = wire.decode(message, item.payload.to_bytes())
            except MessageError as exc:
                self.health.count(CounterKind(kind), "bad message", exc)
                continue
            decoded.append((kind, value, received))
        run: list = []  # consecutive frames: answered together (:meth:`_on_frames`)
        for kind, value, received in decoded:
            if kind == "encoders":
                run.append((value, received))
                continue
            self._on_frames(run)
            run = []
            self._guarded(kind, value)
        self._on_frames(run)

    def _guarded(self, kind: str, value: Any, received: float = 0.0) -> None:
        """Dispatch one input; an unexpected error is logged and counted, and the
        node goes on (a last line: one item must not stop the node)."""
        try:
            if kind == "encoders":
                self._on_frame(value, received)
            elif kind == "trajectory":
                self.handler.trajectory_update(value)
            elif kind == "mode":
                self._on_mode_query(value)
            elif kind == "health":
                self._on_health_query(value)
            else:
                self._on_plant_liveliness(value)
        except Exception as exc:
            log.exception("internal error on %s", kind)
            self.health.count(
                CounterKind.INTERNAL, f"{type(exc).__name__} on {kind}", exc, logging.ERROR
            )

    def _on_frames(self, run: list) -> None:
        """Frames queued together: of those in sequence, the newest the handler takes
        is answered and the others are counted as superseded (the node fell behind);
        the rest (other vehicles, stale, jumps to confirm) go through the handler in
        seq order."""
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
                self._guarded("encoders", frame, received)
                if self.answered > before:
                    answered = frame.seq
            else:
                handler.skip(frame, answered, repeated=frame.seq in seen)
            seen.add(frame.seq)
        taken = {id(item) for item in in_sequence}
        for frame, received in sorted(
            (item for item in run if id(item) not in taken), key=lambda item: item[0].seq
        ):
            self._guarded("encoders", frame, received)

    # ------------------------------------------------------------ handlers

    def _on_frame(self, frame: wire.EncoderFrame, received: float) -> None:
        out = self.handler.frame(frame)
        if out is None:
            return
        torques, limit = out.torques, self.config.vehicle.torque_max
        if not (np.isfinite(torques).all() and (np.abs(torques) <= limit).all()):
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
        interval = 0.0 if self._last_receipt is None else received - self._last_receipt
        self._last_receipt = received
        self._state.put(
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
        self.answered += 1

    def _on_plant_liveliness(self, sample: zenoh.Sample) -> None:
        import zenoh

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
        """Undeclare the token, publishers, subscribers and queryables (idempotent)."""
        self._declarations.close()
        log.info(
            "allocator node %s stopped: %d frame(s) answered; counts: %s",
            self.config.vehicle_id,
            self.answered,
            self.health.summary(),
        )


def serve(
    config: NodeConfig,
    zenoh_config: zenoh.Config,
    stop: threading.Event | None = None,
    max_frames: int | None = None,
) -> AllocatorNode:
    """Open a session, run the node until ``stop`` is set, then undeclare and close.

    Returns the (closed) node, for its counters.
    """
    stop = stop or threading.Event()
    with open_session(zenoh_config) as session:
        node = AllocatorNode(session, config)
        try:
            node.run(stop, max_frames)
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
