"""The allocator node: the controller of one vehicle served over Zenoh.

::

    pcv serve CONFIG [--vehicle ID] [--mode MODE] [--listen tcp/127.0.0.1:PORT]
                     [--connect tcp/127.0.0.1:PORT]

Under ``pcv/<vehicle>/`` (:mod:`allocator.keys`) the node subscribes to
``encoders`` (:class:`~allocator.messages.EncoderFrame`) and ``trajectory``
(:class:`~allocator.messages.TrajectoryUpdate`), answers each frame with a
``torques`` command carrying the frame's seq and stamp, publishes ``state``, serves
the queryables ``mode`` (mode, solver and gain changes, in effect from the next
period) and ``health`` (:mod:`allocator.health`), and declares the liveliness token
``alive/allocator``.

A message that does not decode (``MessageError``), names another vehicle, or whose
seq is not above the last answered one (duplicate, stale, out of order) is
rejected: logged with its reason, counted in :attr:`AllocatorNode.health`, never
acted on.

Restarts. The node watches the plant's liveliness token: once it went away, the
node resets (estimator, trajectory, sequence numbers) when a plant declares the
token again or sends a frame whose seq is not above the last answered one. A first frame with seq > 0 means this node joined a
running plant (an allocator restart): it does not know where the vehicle went
while it was away, so it brings the vehicle to rest at its pose estimate and holds
it there until a trajectory arrives (logged). Zenoh callbacks only put the sample or query into a queue; the
main loop decodes, steps the controller and publishes. SIGINT or SIGTERM stops
the loop; the node then undeclares everything and closes its session.

This module never imports ``sim`` (the plant side) or dartpy.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import messages
from .config import read_toml
from .control import Reference
from .controller import CONTROLLER_MODES, Controller
from .errors import MessageError, PcvError, UnknownModeError
from .health import Health
from .keys import vehicle_keys
from .settings import ControllerSettings, controller_settings_from_table, match_encoder_noise
from .trajectory import Trajectory, trajectory_from_table
from .vehicle import Vehicle, vehicle_of_experiment

log = logging.getLogger("pcv.node")

DEFAULT_VEHICLE = "pcv-1"
DEFAULT_CONTROL_PERIOD = 1e-3  # [s], the plant's default ``[plant] control_period``
POLL_INTERVAL = 0.1  # [s] longest wait of the main loop before it checks for a stop


@dataclass(frozen=True)
class NodeConfig:
    """What the allocator node runs.

    Attributes:
        vehicle_id: the ``<vehicle>`` of the key prefix.
        vehicle: the vehicle model.
        settings: controller settings (gains, estimator, allocator, solver).
        mode: initial controller mode.
        period: nominal control period [s]: the controller's dt per frame (times
            the seq step when frames were skipped).
        trajectory: initial trajectory (t = 0 at plant stamp 0), or None to hold
            the start pose until a trajectory arrives.
        start_pose: (x, y, psi) the estimator starts from [m, m, rad].
    """

    vehicle_id: str
    vehicle: Vehicle
    settings: ControllerSettings
    mode: str = "qp"
    period: float = DEFAULT_CONTROL_PERIOD
    trajectory: Trajectory | None = None
    start_pose: tuple = (0.0, 0.0, 0.0)


def load_node_config(path: str | Path, vehicle_id: str = DEFAULT_VEHICLE,
                     mode: str | None = None) -> NodeConfig:
    """A :class:`NodeConfig` from an experiment file (docs/experiments.md).

    Reads ``vehicle``, ``[controller]``, ``[trajectory]``, ``[plant] control_period``,
    and the encoder model of ``[motor_driver]`` (``counts_per_rev``,
    ``encoder_noise_std``) to match the estimator's angle noise as
    ``sim.experiment`` does. ``mode`` defaults to the file's first mode.

    Raises:
        ConfigError: naming the file, the key and the value.
    """
    root = read_toml(path)
    vehicle = vehicle_of_experiment(root)
    trajectory = trajectory_from_table(root.table("trajectory")) if "trajectory" in root else None
    settings = controller_settings_from_table(root.table("controller", required=False))
    driver = root.table("motor_driver", required=False)
    settings = match_encoder_noise(settings, driver.integer("counts_per_rev", vehicle.counts_per_rev, low=1),
                                   driver.nonnegative("encoder_noise_std", 0.0), vehicle)
    modes = root.raw("modes", list(CONTROLLER_MODES))
    if mode is None:
        if not isinstance(modes, list) or not modes or modes[0] not in CONTROLLER_MODES:
            raise root.error("modes", f"must be a list of {', '.join(CONTROLLER_MODES)}", modes)
        mode = modes[0]
    if mode not in CONTROLLER_MODES:
        raise UnknownModeError(f"--mode: unknown mode {mode!r}; choose one of {', '.join(CONTROLLER_MODES)}")
    period = root.table("plant", required=False).positive("control_period", DEFAULT_CONTROL_PERIOD)
    vehicle_keys(vehicle_id)  # checks the id
    start = tuple(trajectory.start_pose) if trajectory is not None else (0.0, 0.0, 0.0)
    return NodeConfig(vehicle_id, vehicle, settings, mode, period, trajectory, start)


class AllocatorNode:
    """The allocator node on an open Zenoh session.

    Declares its subscribers, publishers, queryable and liveliness token on
    construction; :meth:`run` is the main loop; :meth:`close` undeclares all.

    Attributes:
        answered: frames answered with a command.
        health: counters: rejections by ``"<what>: <reason>"`` (``"encoders:
            duplicate seq"``, ...), fallbacks by status, deadlines, restarts.
    """

    def __init__(self, session, config: NodeConfig):
        import zenoh

        self.config = config
        self.keys = vehicle_keys(config.vehicle_id)
        self.settings = config.settings
        self.mode = config.mode
        self.controller = Controller.from_settings(config.vehicle, config.mode, config.settings,
                                                   pose=config.start_pose)
        self.answered = 0
        self.health = Health("allocator", config.vehicle_id, log)
        self._last_receipt: float | None = None
        self._watchdog_seen = False
        self._plant_lost = False  # its token went away since the last frame
        self._restart()
        # queue.Queue, not SimpleQueue: a SIGINT during SimpleQueue.get(timeout) left
        # the main loop stuck now and then (tests/test_service.py, ~1 run in 5)
        self._inbox: queue.Queue = queue.Queue()
        block = zenoh.CongestionControl.BLOCK
        self._declared = [
            session.declare_subscriber(self.keys.encoders, self._enqueue("encoders")),
            session.declare_subscriber(self.keys.trajectory, self._enqueue("trajectory")),
            session.declare_queryable(self.keys.mode, self._enqueue("mode")),
            session.declare_queryable(self.keys.health, self._enqueue("health")),
            session.liveliness().declare_subscriber(self.keys.alive_plant,
                                                    self._enqueue("plant")),
        ]
        self._torques = session.declare_publisher(self.keys.torques, congestion_control=block,
                                                  express=True)
        self._state = session.declare_publisher(self.keys.state, congestion_control=block)
        self._declared += [self._torques, self._state,
                           session.liveliness().declare_token(self.keys.alive_allocator)]
        log.info("allocator node %s: mode %s, solver %s, period %g s", config.vehicle_id,
                 self.mode, self.settings.solver, config.period)

    def _enqueue(self, kind: str):
        inbox = self._inbox

        def callback(item) -> None:  # on a Zenoh thread: enqueue only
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
        """Handle a batch in arrival order; of several good frames only the newest
        (highest seq) is answered (the others are counted as superseded)."""
        decoded = []
        for kind, item, received in batch:
            if kind in ("mode", "health", "plant"):
                decoded.append((kind, item, received))
                continue
            try:
                value = messages.decode("encoder_frame" if kind == "encoders" else "trajectory",
                                        item.payload.to_bytes())
            except MessageError as exc:
                self._reject(kind, "bad message", exc)
                continue
            decoded.append((kind, value, received))
        own = self.config.vehicle_id
        frames = [i for i, (kind, value, _) in enumerate(decoded)
                  if kind == "encoders" and value.vehicle == own]
        newest = max(frames, key=lambda i: decoded[i][1].seq) if frames else -1
        for index, (kind, value, received) in enumerate(decoded):
            if kind == "encoders":
                if index != newest and value.vehicle == own:
                    self._skip(value, decoded[newest][1].seq)
                else:
                    self._on_frame(value, received)
            elif kind == "trajectory":
                self._on_trajectory(value)
            elif kind == "mode":
                self._on_mode_query(value)
            elif kind == "health":
                self._on_health_query(value)
            else:
                self._on_plant_liveliness(value)

    def _skip(self, frame: messages.EncoderFrame, newest: int) -> None:
        """Reject a frame of a batch that also holds frame ``newest``, by the same
        reasons as :meth:`_on_frame` would."""
        last = self._last_seq
        if frame.seq == newest or frame.seq == last:
            self._reject("encoders", "duplicate seq", f"seq {frame.seq}")
        elif last is not None and frame.seq < last:
            self._reject("encoders", "stale seq", f"seq {frame.seq}, last {last}")
        else:
            self._reject("encoders", "superseded by a newer frame",
                         f"seq {frame.seq}, newest {newest}")

    def _reject(self, kind: str, reason: str, detail) -> None:
        self.health.count(f"{kind}: {reason}", detail)

    def _restart(self) -> None:
        """The state of a node that has seen no frame: controller at the start pose,
        the configured trajectory from plant stamp 0."""
        config = self.config
        self.controller.reset(config.start_pose)
        self.trajectory = config.trajectory
        self.trajectory_start: float | None = 0.0 if config.trajectory is not None else None
        self.hold_pose = np.asarray(config.start_pose, dtype=float)
        self._last_seq: int | None = None
        self._last_stamp = -math.inf

    # ------------------------------------------------------------ handlers

    def _on_frame(self, frame: messages.EncoderFrame, received: float) -> None:
        if frame.vehicle != self.config.vehicle_id:
            return self._reject("encoders", "another vehicle", frame.vehicle)
        if self._plant_lost and self._last_seq is not None and frame.seq <= self._last_seq:
            self._start_over(f"frame {frame.seq} after the plant was lost")
        if self._last_seq is not None and frame.seq <= self._last_seq:
            reason = "duplicate seq" if frame.seq == self._last_seq else "stale seq"
            return self._reject("encoders", reason, f"seq {frame.seq}, last {self._last_seq}")
        if frame.stamp <= self._last_stamp:
            return self._reject("encoders", "stamp not increasing",
                                f"stamp {frame.stamp}, last {self._last_stamp}")
        if self._last_seq is None and frame.seq > 0 and self.trajectory is not None:
            self.health.count("restart: joined a running plant", f"first frame seq {frame.seq}; "
                              "holding the pose estimate until a trajectory arrives")
            self.trajectory = None  # hold_pose: the estimate, which starts at start_pose
        gap = 1 if self._last_seq is None else frame.seq - self._last_seq
        if self.trajectory is not None and self.trajectory_start is None:
            self.trajectory_start = frame.stamp  # a replace without a start stamp
        start = time.perf_counter()
        try:
            out = self.controller.step(frame.positions, frame.rates, self.config.period * gap,
                                       self._reference(frame.stamp))
        except PcvError as exc:
            return self._reject("encoders", "controller refused the frame", exc)
        compute = time.perf_counter() - start
        self._last_seq, self._last_stamp = frame.seq, frame.stamp
        self._count_events(frame, out, compute)
        vehicle = self.config.vehicle_id
        self._torques.put(messages.encode("torque_command", messages.TorqueCommand.from_period(
            vehicle, frame.seq, frame.stamp, self.mode, out)))
        latency = time.perf_counter() - received
        interval = 0.0 if self._last_receipt is None else received - self._last_receipt
        self._last_receipt = received
        self._state.put(messages.encode("allocator_state", messages.AllocatorState.from_period(
            vehicle, frame.seq, frame.stamp, self.mode, self.settings.solver, out,
            messages.PeriodTimings(compute, latency, max(0.0, interval)))))
        self.answered += 1

    def _count_events(self, frame: messages.EncoderFrame, out, compute: float) -> None:
        """Health counters of one answered frame: fallbacks, compute over the period,
        the plant's watchdog tripping (counted once per trip)."""
        allocation = out.allocation
        if allocation.status.startswith("fallback"):
            self.health.count(f"fallback: {allocation.status}", allocation.detail)
        if compute > self.config.period:
            self.health.count("deadline: compute over the period", f"{1e3 * compute:.3f} ms",
                              logging.INFO)
        tripped = bool(np.any(frame.flags.watchdog_tripped))
        if tripped and not self._watchdog_seen:
            self.health.count("plant: watchdog tripped", f"frame {frame.seq}")
        self._watchdog_seen = tripped

    def _on_plant_liveliness(self, sample) -> None:
        """The plant's token: gone (DELETE) marks the plant lost; the node starts over
        when a plant declares its token again or sends a frame not above the last
        answered one (:meth:`_on_frame`). Not reset on the DELETE itself: the last
        frames of a plant that stops may arrive after it."""
        import zenoh

        if sample.kind == zenoh.SampleKind.DELETE:
            self.health.count("plant: lost", sample.key_expr, logging.INFO)
            self._plant_lost = self._last_seq is not None
        elif self._plant_lost:
            self._start_over("a plant declared its token again")

    def _start_over(self, why: str) -> None:
        log.info("plant restarted (%s) after frame %s: resetting the estimator and the "
                 "trajectory", why, self._last_seq)
        self.health.count("restart: plant restarted", why, logging.INFO)
        self._restart()
        self._plant_lost = False

    def _on_health_query(self, query) -> None:
        import json

        report = self.health.report(answered=self.answered, mode=self.mode,
                                    solver=self.settings.solver, last_seq=self._last_seq)
        try:
            query.reply(self.keys.health, json.dumps(report))
        finally:
            query.drop()

    def _reference(self, stamp: float) -> Reference:
        if self.trajectory is None:
            return Reference(self.hold_pose, np.zeros(3), np.zeros(3))
        return self.trajectory.reference(max(0.0, stamp - self.trajectory_start))

    def _on_trajectory(self, update: messages.TrajectoryUpdate) -> None:
        try:
            trajectory = update.apply(self.trajectory)
        except PcvError as exc:
            return self._reject("trajectory", "cannot apply", exc)
        if update.action == "replace":
            self.trajectory_start = update.start_stamp  # None: the next frame's stamp
        self.trajectory = trajectory
        log.info("trajectory %s: %d segment(s), %.3g s", update.action, len(trajectory.segments),
                 trajectory.duration)

    def _on_mode_query(self, query) -> None:
        try:
            payload = query.payload
            request = (messages.ModeRequest() if payload is None
                       else messages.decode("mode_request", payload.to_bytes()))
        except MessageError as exc:
            self._reject("mode", "bad message", exc)
            self._reply(query, False, str(exc))
            return
        if request == messages.ModeRequest():
            self._reply(query, True, "")
            return
        try:
            self._apply(request)
        except PcvError as exc:
            self._reject("mode", "request refused", exc)
            self._reply(query, False, str(exc))
            return
        gains = self.settings.gains
        log.info("mode %s, solver %s, gains kp %s kd %s from the next period", self.mode,
                 self.settings.solver, [float(v) for v in gains.kp], [float(v) for v in gains.kd])
        self._reply(query, True, "")

    def _apply(self, request: messages.ModeRequest) -> None:
        """Switch to the requested settings, all or nothing. The estimator (pose,
        slip window) carries over; the allocator starts without memory."""
        mode = request.mode or self.mode
        settings = self.settings
        if request.solver is not None:
            settings = dataclasses.replace(settings, solver=request.solver)
        if request.gains is not None:
            settings = dataclasses.replace(settings, gains=request.gains)
        self.controller.switch_settings(mode, settings)
        self.mode, self.settings = mode, settings

    def _reply(self, query, accepted: bool, reason: str) -> None:
        reply = messages.ModeReply(accepted, reason, self.mode, self.settings.solver,
                                   self.settings.gains)
        try:
            query.reply(self.keys.mode, messages.encode("mode_reply", reply))
        finally:
            query.drop()  # the get completes when the query is dropped

    def close(self) -> None:
        """Undeclare the token, publishers, subscribers and queryable (idempotent)."""
        while self._declared:
            self._declared.pop().undeclare()
        log.info("allocator node %s stopped: %d frame(s) answered; counts: %s",
                 self.config.vehicle_id, self.answered, self.health.summary())


def serve(config: NodeConfig, zenoh_config, stop: threading.Event | None = None,
          max_frames: int | None = None) -> AllocatorNode:
    """Open a session, run the node until ``stop`` is set, then undeclare and close.

    Returns the (closed) node, for its counters.
    """
    import zenoh

    stop = stop or threading.Event()
    with zenoh.open(zenoh_config) as session:
        node = AllocatorNode(session, config)
        try:
            node.run(stop, max_frames)
        finally:
            node.close()
    return node


def stop_on_signals(stop: threading.Event) -> None:
    """Set ``stop`` on SIGINT and SIGTERM (main thread only)."""
    def handler(signum, _frame) -> None:
        log.info("%s: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
