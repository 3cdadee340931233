"""The live recorder: ``pcv/<vehicle>/**`` of a running Zenoh network into an MCAP file."""

from __future__ import annotations

import contextlib
import logging
import queue
import struct
import threading
import time
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from google.protobuf.message import DecodeError

from allocator import wire
from allocator.errors import NodeNotAnswering
from allocator.recording.writer import (
    _PROTO_CLASSES,
    _STAMP_FIELD,
    WIRE_TOPICS,
    RecordingWriter,
    config_attachments,
)
from allocator.service.zenoh_config import open_session
from allocator.wire import MessageKind
from pcv_proto import pcv_pb2 as pb

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("pcv.record")

# ---------------------------------------------------------------- the Zenoh recorder


def _stamp_of(kind: str, payload: bytes) -> tuple[float, int] | None:
    """(stamp [s], seq) of a stamped payload, None if it does not parse or has none."""
    fields = _STAMP_FIELD.get(kind)
    if fields is None:
        return None
    message = _PROTO_CLASSES[kind]()
    try:
        message.ParseFromString(payload)
    except DecodeError:
        return None
    stamp, seq = fields
    if not message.HasField(stamp) or not 0.0 <= getattr(message, stamp) <= wire.MAX_STAMP:
        return None  # also NaN
    return getattr(message, stamp), getattr(message, seq)


def _write_derived_poses(
    writer: RecordingWriter, kind: str, payload: bytes, stamp: float, seq: int, received: int
) -> None:
    """The Foxglove poses of a state (estimated, desired) or a truth payload."""
    if kind == MessageKind.ALLOCATOR_STATE:
        state = pb.AllocatorState.FromString(payload)
        pose, error = state.estimated_pose_in_world, state.pose_error_in_world
        writer.write_pose("estimated_pose", stamp, (pose.x, pose.y, pose.psi), seq, received)
        writer.write_pose(
            "desired_pose",
            stamp,
            (pose.x + error.x, pose.y + error.y, pose.psi + error.psi),
            seq,
            received,
        )
    elif kind == MessageKind.GROUND_TRUTH:
        pose = pb.GroundTruth.FromString(payload).pose_in_world
        writer.write_pose("truth_pose", stamp, (pose.x, pose.y, pose.psi), seq, received)


class ZenohRecorder:
    """Subscribes to ``pcv/<vehicle>/**`` on an open Zenoh session and writes what
    arrives. The callback only enqueues; :meth:`run` writes, flushing after each batch.

    Attributes:
        skipped: count per reason of samples not written (another key, no stamp).
    """

    def __init__(self, session: zenoh.Session, writer: RecordingWriter) -> None:
        self.writer = writer
        self.prefix = writer.topics["encoders"].removesuffix("encoders")
        self.skipped: Counter[str] = Counter()
        self._inbox: queue.Queue[tuple[str, bytes, int]] = queue.Queue()
        self._last_stamp = 0.0
        inbox = self._inbox

        def callback(sample: zenoh.Sample) -> None:  # on a Zenoh thread: enqueue only
            inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

        self._declarations = contextlib.ExitStack()  # undeclared by close()
        self._declarations.enter_context(session.declare_subscriber(f"{self.prefix}**", callback))

    def _write(self, key: str, payload: bytes, received: int) -> None:
        """Write one sample; one that cannot be written is skipped and counted (the
        recorder keeps running whatever arrives)."""
        try:
            self._write_sample(key, payload, received)
        except (struct.error, ValueError, OverflowError, DecodeError) as exc:
            reason = f"{key.removeprefix(self.prefix)}: not writable ({type(exc).__name__})"
            self.skipped[reason] += 1
            log.warning("recorder: %s: %s", reason, exc)

    def _write_sample(self, key: str, payload: bytes, received: int) -> None:
        suffix = key.removeprefix(self.prefix)
        kind = WIRE_TOPICS.get(suffix)
        if kind is None:
            self.skipped[f"{suffix}: not a recorded key"] += 1
            return
        if kind == MessageKind.ALLOCATOR_STATE:
            # the key carries AllocatorStates (several periods); the recording one
            # AllocatorState record per period, as an in-process recording
            states = pb.AllocatorStates.FromString(payload).states
            if not states:
                self.skipped[f"{suffix}: no state (or not an AllocatorStates)"] += 1
            for state in states:
                self._write_message(suffix, kind, state.SerializeToString(), received)
            return
        self._write_message(suffix, kind, payload, received)

    def _write_message(self, suffix: str, kind: str, payload: bytes, received: int) -> None:
        if kind == MessageKind.TRAJECTORY:
            stamp, seq = self._last_stamp, 0
        else:
            stamped = _stamp_of(kind, payload)
            if stamped is None:
                self.skipped[f"{suffix}: no stamp in 0 .. MAX_STAMP (or not a {kind})"] += 1
                return
            stamp, seq = stamped
            self._last_stamp = max(self._last_stamp, stamp)
        self.writer.write(suffix, payload, stamp, seq, received)
        _write_derived_poses(self.writer, kind, payload, stamp, seq, received)

    def run(
        self,
        stop: threading.Event,
        duration: float | None = None,
        poll: float = 0.1,
        check: ArrivalCheck | None = None,
    ) -> None:
        """Write until ``stop`` is set (or ``duration`` s of wall time passed); ``check``
        looks at the counts after every poll (and may raise)."""
        deadline = None if duration is None else time.monotonic() + duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            try:
                self._write(*self._inbox.get(timeout=poll))
                self._write_queued()
            except queue.Empty:
                pass
            if check is not None:
                check(self.writer.counts, time.monotonic())

    def _write_queued(self) -> None:
        """Write every queued sample, then flush."""
        while not self._inbox.empty():
            self._write(*self._inbox.get_nowait())  # the only consumer: never empty here
        self.writer.flush()

    def close(self) -> None:
        """Undeclare the subscriber, write what is still queued (idempotent)."""
        self._declarations.close()
        self._write_queued()


class ArrivalCheck:
    """What a live recording is missing, said while it records: the documented failure
    is a recorder that reaches the allocator node but not the plant (peers do not
    forward), which records states and commands but no encoder frame and no truth.

    - messages of the vehicle arrive but no encoder frame ``grace`` s after the first:
      :class:`~allocator.errors.NodeNotAnswering` (the allocator only answers frames,
      so the plant publishes them where the recorder does not listen);
    - encoder frames but no ground truth ``grace`` s after the first frame: a warning
      (a real vehicle has none; ``pcv plot`` needs it);
    - nothing at all after ``quiet`` s: a warning (once).
    """

    def __init__(self, prefix: str, grace: float = 3.0, quiet: float = 10.0) -> None:
        self.prefix, self.grace, self.quiet = prefix, grace, quiet
        self._start = time.monotonic()
        self._first: float | None = None  # when the first message of the vehicle arrived
        self._first_frame: float | None = None
        self._warned: set[str] = set()

    def __call__(self, counts: Counter[str], now: float) -> None:
        if counts and self._first is None:
            self._first = now
        if counts["encoders"] and self._first_frame is None:
            self._first_frame = now
        if self._first is None:
            if now - self._start >= self.quiet and "quiet" not in self._warned:
                self._warned.add("quiet")
                log.warning(
                    "nothing on %s** after %.0f s: are the nodes running, and does the "
                    "recorder reach the plant and the allocator (docs/recording.md)?",
                    self.prefix,
                    self.quiet,
                )
            return
        if self._first_frame is None and now - self._first >= self.grace:
            heard = ", ".join(sorted(counts))
            raise NodeNotAnswering(
                f"no encoder frames on {self.prefix}encoders ({heard} arrive): the recorder "
                "does not reach the plant; peers do not forward, so listen and let both "
                "nodes connect to the recorder (docs/recording.md)"
            )
        if (
            self._first_frame is not None
            and not counts["truth"]
            and now - self._first_frame >= self.grace
            and "truth" not in self._warned
        ):
            self._warned.add("truth")
            log.warning(
                "no ground truth on %struth: the recording has no true path "
                "(pcv plot needs it; a real vehicle publishes none)",
                self.prefix,
            )

    def final(self, counts: Counter[str]) -> None:
        """At the end of the recording: nothing usable is an error.

        Raises:
            NodeNotAnswering: no encoder frame was recorded.
        """
        if not counts["encoders"]:
            heard = ", ".join(sorted(counts)) or "nothing"
            raise NodeNotAnswering(
                f"no encoder frames on {self.prefix}encoders (recorded: {heard}): is the "
                "plant running, and does the recorder reach it (docs/recording.md)?"
            )


def record_zenoh(
    path: str | Path,
    vehicle: str,
    zenoh_config: zenoh.Config,
    stop: threading.Event,
    duration: float | None = None,
    config: str | Path | None = None,
    compress: bool = False,
    ready: threading.Event | None = None,
    check_arrivals: bool = False,
) -> RecordingWriter:
    """Record ``pcv/<vehicle>/**`` from a live network into ``path`` until ``stop``
    (or ``duration`` s of wall time). ``config``: the experiment file the nodes run,
    attached so that the recording can be replayed without it. ``ready`` is set once
    subscribed. ``check_arrivals``: say what is missing while recording
    (:class:`ArrivalCheck`). Returns the closed writer (its ``counts``).

    Raises:
        SessionOpenError: the session cannot be opened (no file is written).
        NodeNotAnswering: with ``check_arrivals``, no encoder frame arrived (the file
            is written with what did arrive).
    """
    attachments, info = config_attachments(config) if config is not None else ({}, {})
    if config is not None:
        from allocator.config import read_toml
        from allocator.service.node_config import DEFAULT_CONTROL_PERIOD

        plant = read_toml(config).table("plant", required=False)
        info["control_period"] = repr(plant.positive("control_period", DEFAULT_CONTROL_PERIOD))
    info.update(source="zenoh", reference_clock="stamp")
    with open_session(zenoh_config) as session:  # before the file: a failure writes nothing
        writer = RecordingWriter(path, vehicle, info, attachments, compress)
        try:
            recorder = ZenohRecorder(session, writer)
            check = ArrivalCheck(recorder.prefix) if check_arrivals else None
            log.info("recording %s** into %s", recorder.prefix, path)
            if ready is not None:
                ready.set()
            try:
                recorder.run(stop, duration, check=check)
            finally:
                recorder.close()
        finally:
            writer.close()
        if check is not None:
            check.final(writer.counts)
    summary = ", ".join(f"{k}: {n}" for k, n in sorted(writer.counts.items())) or "nothing"
    log.info("recorded %s: %s", path, summary)
    if recorder.skipped:
        log.warning("not recorded: %s", dict(recorder.skipped))
    return writer
