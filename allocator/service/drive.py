"""``pcv drive``: send a trajectory to a running allocator node and watch it follow.

::

    pcv drive CONFIG [--vehicle ID] [--connect tcp/127.0.0.1:PORT] [--listen ...]
                     [--duration S] [--trajectory FILE] [--json FILE]

The trajectory is the ``[trajectory]`` table of ``--trajectory FILE`` (any TOML file
holding one) or else of the experiment file ``CONFIG``. The client waits for the
allocator of ``pcv/<vehicle>/`` (its liveliness token and an answered health query,
:func:`allocator.service.waits.wait_for_node`), publishes the trajectory as a replace
on ``trajectory`` and confirms it with a second empty mode query (the node handles its
inbox in order, so once answered the trajectory is in effect). Its t = 0 is the newest
plant stamp seen in the allocator's state, or plant stamp 0 when no state arrived yet
(the allocator waits for a plant).

It then streams ``state`` as one live line (a redrawn line on a terminal, else a line
per second): seq, plant time, estimated pose, tracking error E, the four wheels'
rolling slip ratios, solver status and mode, and whether the allocator's desired pose
(estimated pose + pose error) is that of the sent trajectory. E is the state's
``tracking_error`` when the allocator knows it, else the distance from the desired to
the true pose when the plant's ``truth`` reaches this session (connect to the plant
too, or let it connect here: peers do not forward), else ``n/a``. It stops at the end
of ``duration`` or on SIGINT/SIGTERM, undeclares, closes its session and prints a
summary (:class:`DriveSummary`).

This module never imports ``pcv_sim`` (the plant side) or dartpy.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from allocator import wire
from allocator.config import read_toml
from allocator.control.trajectory import Trajectory, trajectory_from_table
from allocator.errors import DriveError, MessageError
from allocator.evaluation.metrics import tracking_error
from allocator.service.waits import NodeNotAnswering, wait_for_node
from allocator.service.zenoh_config import connect_endpoints, open_session
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("pcv.drive")

START_TIMEOUT = 30.0  # [s] wait for the allocator to appear
QUERY_TIMEOUT = 5.0  # [s] one mode query
POLL_INTERVAL = 0.1  # [s] longest wait before the loop checks for a stop or redraws
FOLLOW_TOLERANCE = 1e-9  # [m] desired pose equal to the sent trajectory's
PAIRING_WINDOW = 4096  # states / truths kept while waiting for their partner


def load_drive_trajectory(
    config: str | Path, trajectory_file: str | Path | None = None
) -> Trajectory:
    """The ``[trajectory]`` table of ``trajectory_file``, else of the experiment file.

    Raises:
        ConfigError: naming the file, the key and the value (also ``blend`` and
            ``stop_ramp``, which the wire message does not carry).
    """
    root = read_toml(trajectory_file if trajectory_file is not None else config)
    table = root.table("trajectory")
    trajectory = trajectory_from_table(table)
    for key in ("blend", "stop_ramp"):  # pcv.v1.Trajectory carries segments only
        if getattr(trajectory, key) > 0.0:
            raise table.error(key, "is not carried over the wire by pcv drive yet", table.data[key])
    return trajectory


@dataclass
class DriveSummary:
    """What the client saw.

    Attributes:
        vehicle: the vehicle id.
        start_stamp: plant stamp [s] of the sent trajectory's t = 0 (None: not sent).
        states: allocator states received after the trajectory was sent.
        first_seq, last_seq: frame seqs of the first and last of them.
        following: of these, how many had the desired pose of the sent trajectory.
        first_following_seq: seq of the first such state.
        max_deviation_m: largest distance of a desired pose from the sent trajectory's,
            over the states from ``first_following_seq`` on.
        errors: states with a tracking error E (from the state or the truth).
        mean_error_m, max_error_m: E over those.
        pose: the last estimated pose (x, y, psi) [m, m, rad].
        mode, status: the last state's mode and allocation status.
        rejected: payloads that did not decode, per key.
    """

    vehicle: str
    start_stamp: float | None = None
    states: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    following: int = 0
    first_following_seq: int | None = None
    max_deviation_m: float = 0.0
    errors: int = 0
    mean_error_m: float | None = None
    max_error_m: float | None = None
    pose: list | None = None
    mode: str = ""
    status: str = ""
    rejected: dict = field(default_factory=dict)

    def text(self) -> str:
        if self.states == 0:
            return f"drive {self.vehicle}: no allocator state received"
        line = (
            f"drive {self.vehicle}: {self.states} state(s), seq {self.first_seq}..{self.last_seq};"
            f" on the sent trajectory: {self.following}"
        )
        if self.first_following_seq is not None:
            line += (
                f" from seq {self.first_following_seq} (max deviation {self.max_deviation_m:.2g} m)"
            )
        if self.errors and self.mean_error_m is not None and self.max_error_m is not None:
            line += (
                f"; E mean {100 * self.mean_error_m:.2f} cm, max "
                f"{100 * self.max_error_m:.2f} cm over {self.errors} state(s)"
            )
        return line


class DriveClient:
    """The client on an open Zenoh session: declares on construction,
    :meth:`send` the trajectory, :meth:`stream` the states, :meth:`close`."""

    def __init__(self, session: zenoh.Session, vehicle_id: str, trajectory: Trajectory) -> None:
        self.session, self.trajectory = session, trajectory
        self.keys = vehicle_keys(vehicle_id)
        self.summary = DriveSummary(vehicle_id)
        # not SimpleQueue: see allocator/service/node.py
        self._inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self._desired: collections.OrderedDict[int, NDArray[np.float64]] = collections.OrderedDict()
        self._truth: collections.OrderedDict[int, NDArray[np.float64]] = collections.OrderedDict()
        self._error_sum = 0.0
        self._last: wire.AllocatorState | None = None
        self._last_error: float | None = None
        self._last_following = False
        self._newest_stamp: float | None = None
        self._declarations = contextlib.ExitStack()  # undeclared in reverse order by close()
        declare = self._declarations.enter_context
        declare(session.declare_subscriber(self.keys.state, self._enqueue("state")))
        declare(session.declare_subscriber(self.keys.truth, self._enqueue("truth")))
        self._publisher = declare(session.declare_publisher(self.keys.trajectory))

    def _enqueue(self, kind: str) -> Callable[[zenoh.Sample], None]:
        inbox = self._inbox

        def callback(sample: zenoh.Sample) -> None:  # on a Zenoh thread: enqueue only
            inbox.put((kind, sample.payload.to_bytes()))

        return callback

    # ------------------------------------------------------------ start

    def _mode_query(self) -> wire.ModeReply | None:
        replies = self.session.get(
            self.keys.mode,
            timeout=QUERY_TIMEOUT,
            payload=wire.encode(MessageKind.MODE_REQUEST, wire.ModeRequest()),
        )
        for reply in replies:
            if reply.ok is not None:
                return wire.decode(MessageKind.MODE_REPLY, reply.ok.payload.to_bytes())
        return None

    def wait_for_allocator(self, stop: threading.Event, timeout: float | None = None) -> bool:
        """Until the allocator's token is alive and it answers a health query (after our
        subscriber declarations, so it knows where to send its states):
        :func:`allocator.service.waits.wait_for_node`. False if stopped first.

        Raises:
            DriveError: not within ``timeout`` (default :data:`START_TIMEOUT`).
        """
        timeout = START_TIMEOUT if timeout is None else timeout
        try:
            return (
                wait_for_node(
                    self.session, self.summary.vehicle, timeout, self._publisher, stop, token=True
                )
                is not None
            )
        except NodeNotAnswering:
            raise DriveError(
                f"no allocator on {self.keys.alive_allocator} within {timeout:g} s"
            ) from None

    def send(self) -> wire.ModeReply:
        """Publish the trajectory (t = 0 at the newest plant stamp seen, else 0) and
        confirm it with an empty mode query; returns the reply (the active settings).

        Raises:
            DriveError: the allocator did not answer the confirmation.
        """
        self._drain()  # states seen so far: the plant clock, if a plant runs
        start = self._newest_stamp if self._newest_stamp is not None else 0.0
        self._publisher.put(
            wire.encode(
                MessageKind.TRAJECTORY,
                wire.TrajectoryUpdate.from_trajectory(self.trajectory, start_stamp=start),
            )
        )
        reply = self._mode_query()
        if reply is None:
            raise DriveError(f"the allocator on {self.keys.mode} did not confirm the trajectory")
        self.summary.start_stamp = start
        log.info(
            "trajectory sent: %d segment(s), %.3g s, t = 0 at plant stamp %g; mode %s, solver %s",
            len(self.trajectory.segments),
            self.trajectory.duration,
            start,
            reply.mode,
            reply.solver,
        )
        return reply

    def _drain(self) -> None:
        while True:
            try:
                kind, payload = self._inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "state":
                try:
                    batch = wire.decode(MessageKind.ALLOCATOR_STATES, payload)
                    self._newest_stamp = batch.states[-1].frame_stamp
                except MessageError:
                    pass

    # ------------------------------------------------------------ stream

    def stream(
        self,
        stop: threading.Event,
        duration: float | None = None,
        out: IO[str] | None = None,
        live: bool | None = None,
        interval: float = 1.0,
    ) -> DriveSummary:
        """Handle states and truths until ``stop`` is set or ``duration`` [s] of wall
        time has passed; write the live line to ``out`` (a redrawn line if ``live``,
        default: ``out`` is a terminal; else one line per ``interval``)."""
        out = sys.stdout if out is None else out
        live = out.isatty() if live is None else live
        period = 0.1 if live else interval
        end = math.inf if duration is None else time.monotonic() + duration
        next_line = time.monotonic() + period
        drawn = False
        while not stop.is_set() and time.monotonic() < end:
            try:
                batch = [
                    self._inbox.get(timeout=min(POLL_INTERVAL, max(0.0, end - time.monotonic())))
                ]
            except queue.Empty:
                batch = []
            while True:
                try:
                    batch.append(self._inbox.get_nowait())
                except queue.Empty:
                    break
            for kind, payload in batch:
                self._handle(kind, payload)
            if time.monotonic() >= next_line:
                next_line += period
                line = self.line()
                if live:
                    out.write("\r" + line + "\x1b[K")
                    drawn = True
                else:
                    out.write(line + "\n")
                out.flush()
        if drawn:
            out.write("\n")
            out.flush()
        return self.summary

    def _handle(self, kind: str, payload: bytes) -> None:
        try:
            message = MessageKind.ALLOCATOR_STATES if kind == "state" else MessageKind.GROUND_TRUTH
            value = wire.decode(message, payload)
        except MessageError as exc:
            self.summary.rejected[kind] = self.summary.rejected.get(kind, 0) + 1
            log.warning("rejected %s (%s)", kind, exc)
            return
        if kind == "truth":
            self._pair(value.seq, truth=np.asarray(value.pose[:2], dtype=float))
        else:
            for state in value.states:  # a batch of consecutive periods, oldest first
                self._on_state(state)

    def _on_state(self, state: wire.AllocatorState) -> None:
        s = self.summary
        s.states += 1
        s.first_seq = state.frame_seq if s.first_seq is None else s.first_seq
        s.last_seq, s.mode, s.status = state.frame_seq, state.mode, state.status
        s.pose = [float(v) for v in state.pose]
        self._last = state
        desired = np.asarray(state.pose[:2], dtype=float) + np.asarray(
            state.pose_error[:2], dtype=float
        )
        t = max(0.0, state.frame_stamp - (s.start_stamp or 0.0))
        deviation = float(tracking_error(desired, self.trajectory.reference(t).pose))
        self._last_following = deviation <= FOLLOW_TOLERANCE
        if self._last_following:
            s.following += 1
            if s.first_following_seq is None:
                s.first_following_seq = state.frame_seq
        if s.first_following_seq is not None:
            s.max_deviation_m = max(s.max_deviation_m, deviation)
        if state.tracking_error is not None:
            self._record_error(state.tracking_error)
        else:
            self._pair(state.frame_seq, desired=desired)

    def _pair(
        self,
        seq: int,
        desired: NDArray[np.float64] | None = None,
        truth: NDArray[np.float64] | None = None,
    ) -> None:
        """E from a state's desired pose and the truth of the same frame, whichever
        arrives second."""
        pose = desired if desired is not None else truth
        if pose is None:  # neither: nothing to pair
            return
        mine, other = (
            (self._desired, self._truth) if desired is not None else (self._truth, self._desired)
        )
        partner = other.pop(seq, None)
        if partner is None:
            mine[seq] = pose
            while len(mine) > PAIRING_WINDOW:
                mine.popitem(last=False)
            return
        self._record_error(float(tracking_error(partner, pose)))

    def _record_error(self, error: float) -> None:
        s = self.summary
        s.errors += 1
        self._error_sum += error
        s.mean_error_m = self._error_sum / s.errors
        s.max_error_m = error if s.max_error_m is None else max(s.max_error_m, error)
        self._last_error = error

    def line(self) -> str:
        """The live line of the newest state."""
        state = self._last
        if state is None:
            return f"{self.keys.state}: waiting for the allocator's state"
        x, y, psi = state.pose
        error = "n/a" if self._last_error is None else f"{100 * self._last_error:6.2f} cm"
        slip = " ".join(f"{v:+.3f}" for v in state.slip[0::2])
        follows = "on trajectory" if self._last_following else "NOT on the sent trajectory"
        return (
            f"seq {state.frame_seq:>7}  t {state.frame_stamp:8.3f} s  pose ({x:+.3f}, {y:+.3f}) m "
            f"{math.degrees(psi):+6.1f} deg  E {error}  slip {slip}  {state.status}  "
            f"{state.mode}  {follows}"
        )

    def close(self) -> None:
        """Undeclare the subscribers and the publisher (idempotent)."""
        self._declarations.close()


def drive(
    zenoh_config: zenoh.Config,
    vehicle_id: str,
    trajectory: Trajectory,
    stop: threading.Event | None = None,
    duration: float | None = None,
    out: IO[str] | None = None,
    live: bool | None = None,
    json_file: str | Path | None = None,
) -> DriveSummary:
    """``pcv drive``: open a session, wait for the allocator, send the trajectory,
    stream its state until ``stop`` or ``duration``, then undeclare and close.

    Raises:
        DriveError: no allocator, or it did not confirm the trajectory.
    """
    stop = stop or threading.Event()
    started = time.monotonic()
    with open_session(zenoh_config) as session:
        client = DriveClient(session, vehicle_id, trajectory)
        try:
            try:
                found = client.wait_for_allocator(stop)
            except DriveError as exc:  # the likely cause, where it looked
                where = ", ".join(connect_endpoints(zenoh_config)) or "its listen endpoint"
                raise DriveError(
                    f"{exc}: is `pcv serve --vehicle {vehicle_id}` running, and reachable "
                    f"on {where}?"
                ) from None
            if found and not stop.is_set():
                client.send()
                left = (
                    None if duration is None else max(0.0, duration - (time.monotonic() - started))
                )
                client.stream(stop, left, out, live)
        finally:
            client.close()
    summary = client.summary
    log.info("%s", summary.text())
    if json_file is not None:
        Path(json_file).parent.mkdir(parents=True, exist_ok=True)
        Path(json_file).write_text(json.dumps(asdict(summary), indent=2))
    return summary
