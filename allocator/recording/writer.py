"""MCAP recordings of one vehicle's messages, with the protobuf schemas embedded.

::

    pcv run CONFIG --mode qp --record run.mcap       # an in-process run
    pcv record run.mcap --vehicle pcv-1 --connect tcp/127.0.0.1:7447 [--config CONFIG]

A recording holds, each on a topic named after its Zenoh key (:mod:`allocator.wire.keys`),
the payloads of ``encoders``, ``torques``, ``state``, ``trajectory`` and, in
simulation, ``truth``, byte for byte as :func:`allocator.wire.codec.encode` writes
them (schema ``pcv.v1.*``, encoding ``protobuf``), plus three derived
``foxglove.PoseInFrame`` topics ``pcv/<vehicle>/foxglove/{estimated,desired,truth}_pose``
for Foxglove's 3D panel. Log times are the messages' plant-clock stamps [ns]
(``stamp`` or ``frame_stamp``; a trajectory takes the newest stamp seen before it);
the MCAP sequence is the frame seq. Metadata ``pcv.recording`` and attachments
``experiment.toml`` and ``vehicle.toml`` carry what :mod:`allocator.recording.replay` needs to
rebuild the controller. docs/recording.md has the layout.

**Truncation-safe.** By default messages are not chunked: every message is its own
MCAP record, and the file is flushed to the operating system after each control
period (or each batch of the live recorder), so a process killed at any point leaves
a file whose complete records :func:`read_recording` reads back (``truncated`` is
then True). ``compress=True`` writes zstd chunks of :data:`CHUNK_SIZE` instead:
smaller files, but a kill loses the chunk being built.

This module imports the allocator, protobuf and mcap; never ``pcv_sim`` or dartpy
(the Zenoh recorder imports zenoh when it runs).
"""

from __future__ import annotations

import logging
import math
import tomllib
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from google.protobuf.message import Message

from allocator import wire
from allocator.errors import RecordingError
from allocator.extras import needs_extra
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys
from pcv_proto import foxglove_pb2 as fg
from pcv_proto import pcv_pb2 as pb

with needs_extra("record", "allocator.recording (MCAP recordings)"):
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter
    from mcap_protobuf.schema import build_file_descriptor_set

log = logging.getLogger("pcv.record")

FORMAT_VERSION = "1"  #: ``pcv.recording`` ``format_version`` written here
METADATA_NAME = "pcv.recording"
EXPERIMENT_ATTACHMENT = "experiment.toml"
VEHICLE_ATTACHMENT = "vehicle.toml"
PROFILE = ""  # no ROS profile: plain protobuf channels
CHUNK_SIZE = 256 * 1024  #: [bytes] chunk size of compressed recordings
WORLD_FRAME = "world"  #: frame_id of the Foxglove poses (W)

#: key suffix -> message kind of :mod:`allocator.wire.codec`, in the order written
WIRE_TOPICS = {
    "encoders": MessageKind.ENCODER_FRAME,
    "torques": MessageKind.TORQUE_COMMAND,
    "state": MessageKind.ALLOCATOR_STATE,
    "truth": MessageKind.GROUND_TRUTH,
    "trajectory": MessageKind.TRAJECTORY,
}
POSE_TOPICS = ("estimated_pose", "desired_pose", "truth_pose")  #: under ``foxglove/``
_PROTO_CLASSES: dict[str, type[Message]] = {  # MessageKind members are str
    MessageKind.ENCODER_FRAME: pb.EncoderFrame,
    MessageKind.TORQUE_COMMAND: pb.TorqueCommand,
    MessageKind.ALLOCATOR_STATE: pb.AllocatorState,
    MessageKind.GROUND_TRUTH: pb.GroundTruth,
    MessageKind.TRAJECTORY: pb.Trajectory,
    "pose": fg.PoseInFrame,
}
_STAMP_FIELD: dict[str, tuple[str, str]] = {  # MessageKind members are str
    MessageKind.ENCODER_FRAME: ("stamp", "seq"),
    MessageKind.GROUND_TRUTH: ("stamp", "seq"),
    MessageKind.TORQUE_COMMAND: ("frame_stamp", "frame_seq"),
    MessageKind.ALLOCATOR_STATE: ("frame_stamp", "frame_seq"),
}


def nanoseconds(stamp: float) -> int:
    """A plant-clock stamp [s] as an MCAP time [ns] (>= 0)."""
    return max(0, round(stamp * 1e9))


def topic_names(vehicle: str) -> dict[str, str]:
    """Suffix (``encoders``, ..., ``foxglove/estimated_pose``, ...) -> topic for ``vehicle``.

    Raises:
        InputError: a bad vehicle id.
    """
    keys = vehicle_keys(vehicle)
    prefix = keys.encoders.removesuffix("encoders")
    names = {suffix: getattr(keys, suffix) for suffix in WIRE_TOPICS}
    names.update({f"foxglove/{name}": f"{prefix}foxglove/{name}" for name in POSE_TOPICS})
    return names


def _quaternion_z(psi: float) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation by ``psi`` [rad] about z."""
    return 0.0, 0.0, math.sin(0.5 * psi), math.cos(0.5 * psi)


def pose_message(stamp: float, pose: Iterable[float]) -> fg.PoseInFrame:
    """A ``foxglove.PoseInFrame`` in W of a planar pose (x, y, psi) [m, m, rad] at
    plant time ``stamp`` [s]."""
    x, y, psi = (float(v) for v in pose)
    qx, qy, qz, qw = _quaternion_z(psi)
    nanos = nanoseconds(stamp)
    message = fg.PoseInFrame(frame_id=WORLD_FRAME)
    message.timestamp.seconds, message.timestamp.nanos = divmod(nanos, 1_000_000_000)
    message.pose.position.x, message.pose.position.y = x, y
    o = message.pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return message


# ---------------------------------------------------------------- writing


class RecordingWriter:
    """Writes one vehicle's messages to an MCAP file.

    Args:
        path: the file (created or overwritten).
        vehicle: the vehicle id of the topics.
        info: the ``pcv.recording`` metadata (string values); ``format_version`` and
            ``vehicle`` are added.
        attachments: name -> (media type, bytes), written right after the header so a
            truncated file keeps them.
        compress: zstd chunks of :data:`CHUNK_SIZE` instead of one record per message.

    Raises:
        RecordingError: the file cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        vehicle: str,
        info: dict | None = None,
        attachments: dict | None = None,
        compress: bool = False,
    ):
        self.path = Path(path)
        self.vehicle = vehicle
        self.topics = topic_names(vehicle)
        self.counts: Counter[str] = Counter()  # messages written per suffix
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = self.path.open("wb")
        except OSError as exc:
            raise RecordingError(f"{path}: cannot create the recording: {exc}") from None
        self._writer = McapWriter(
            self._file,
            chunk_size=CHUNK_SIZE,
            compression=CompressionType.ZSTD if compress else CompressionType.NONE,
            use_chunking=compress,
        )
        self._writer.start(profile=PROFILE, library=f"pcv-allocator recording {FORMAT_VERSION}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False
        metadata = {"format_version": FORMAT_VERSION, "vehicle": vehicle}
        metadata.update({str(k): str(v) for k, v in (info or {}).items()})
        self._writer.add_metadata(METADATA_NAME, metadata)
        for name, (media_type, data) in (attachments or {}).items():
            self._writer.add_attachment(0, 0, name, media_type, data)
        self.flush()

    def _channel(self, suffix: str, kind: str) -> int:
        channel = self._channels.get(suffix)
        if channel is None:
            message_class = _PROTO_CLASSES[kind]
            name = message_class.DESCRIPTOR.full_name
            schema = self._schemas.get(name)
            if schema is None:
                schema = self._schemas[name] = self._writer.register_schema(
                    name, "protobuf", build_file_descriptor_set(message_class).SerializeToString()
                )
            channel = self._channels[suffix] = self._writer.register_channel(
                self.topics[suffix], "protobuf", schema, {"kind": kind}
            )
        return channel

    def write(
        self,
        suffix: str,
        payload: bytes,
        stamp: float,
        sequence: int = 0,
        publish_time: int | None = None,
    ) -> None:
        """Write one payload on ``pcv/<vehicle>/<suffix>``.

        Args:
            suffix: a key of :data:`WIRE_TOPICS` or ``foxglove/<pose topic>``.
            payload: the serialized message.
            stamp: its plant-clock time [s], the log time.
            sequence: the frame seq (taken modulo 2^32).
            publish_time: [ns] when it was published (default: the log time).
        """
        log_time = nanoseconds(stamp)
        self.write_raw(
            suffix,
            WIRE_TOPICS.get(suffix, "pose"),
            payload,
            log_time,
            log_time if publish_time is None else publish_time,
            sequence,
        )

    def write_raw(
        self,
        suffix: str,
        kind: str,
        payload: bytes,
        log_time: int,
        publish_time: int,
        sequence: int = 0,
    ) -> None:
        """Write a payload of message ``kind`` on ``pcv/<vehicle>/<suffix>`` (any
        suffix, e.g. ``replay/qp/torques``) with times in [ns]."""
        if suffix not in self.topics:
            self.topics[suffix] = f"{self.topics['encoders'].removesuffix('encoders')}{suffix}"
        self._writer.add_message(
            self._channel(suffix, kind), log_time, payload, publish_time, sequence & 0xFFFFFFFF
        )
        self.counts[suffix] += 1

    def write_value(self, suffix: str, value: Any, stamp: float, sequence: int = 0) -> None:
        """Encode a library value (:func:`allocator.wire.codec.encode`) and write it on a
        wire topic (:data:`WIRE_TOPICS`)."""
        self.write(suffix, wire.encode(WIRE_TOPICS[suffix], value), stamp, sequence)

    def write_value_as(
        self, suffix: str, kind: str, value: Any, stamp: float, sequence: int = 0
    ) -> None:
        """Encode a library value of message ``kind`` and write it on any suffix."""
        log_time = nanoseconds(stamp)
        self.write_raw(suffix, kind, wire.encode(kind, value), log_time, log_time, sequence)

    def write_pose(
        self,
        name: str,
        stamp: float,
        pose: Iterable[float],
        sequence: int = 0,
        publish_time: int | None = None,
    ) -> None:
        """Write a planar pose (x, y, psi) in W [m, m, rad] on ``foxglove/<name>``."""
        self.write(
            f"foxglove/{name}",
            pose_message(stamp, pose).SerializeToString(),
            stamp,
            sequence,
            publish_time,
        )

    def add_metadata(self, name: str, data: dict) -> None:
        """Write a metadata record (string keys and values)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Hand what was written to the operating system (a kill keeps it)."""
        if not self._closed:
            self._file.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self._closed:
            return
        try:
            self._writer.finish()
        finally:
            self._closed = True
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def _text_of(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read it to attach it: {exc}") from None


def config_attachments(config: str | Path) -> tuple[dict, dict]:
    """The attachments (experiment and vehicle files) and metadata of an experiment file.

    Returns:
        ``(attachments, info)``: attachments as :class:`RecordingWriter` takes them;
        info ``config`` (the path), ``vehicle_file`` (the file's ``vehicle`` value).

    Raises:
        RecordingError: the file or its vehicle file cannot be read.
    """
    config = Path(config)
    text = _text_of(config)
    try:
        vehicle_file = tomllib.loads(text.decode())["vehicle"]
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise RecordingError(
            f"{config}: not an experiment file with a 'vehicle' key ({type(exc).__name__}: {exc})"
        ) from None
    vehicle_path = Path(vehicle_file)
    if not vehicle_path.is_absolute():
        vehicle_path = config.parent / vehicle_path
    attachments = {
        EXPERIMENT_ATTACHMENT: ("application/toml", text),
        VEHICLE_ATTACHMENT: ("application/toml", _text_of(vehicle_path)),
    }
    return attachments, {"config": str(config), "vehicle_file": str(vehicle_file)}
