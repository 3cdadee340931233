"""MCAP recordings of one vehicle's messages, with the protobuf schemas embedded.

::

    pcv run CONFIG --mode qp --record run.mcap       # an in-process run
    pcv record run.mcap --vehicle pcv-1 --connect tcp/127.0.0.1:7447 [--config CONFIG]

A recording holds, each on a topic named after its Zenoh key (:mod:`allocator.wire.keys`),
the payloads of ``encoders``, ``torques``, ``state``, ``trajectory`` and, in
simulation, ``truth``, byte for byte as :func:`allocator.wire.messages.encode` writes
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

This module imports the allocator, protobuf and mcap; never ``sim`` or dartpy
(the Zenoh recorder imports zenoh when it runs).
"""

from __future__ import annotations

import json
import logging
import math
import queue
import struct
import threading
import time
import tomllib
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import IO, NamedTuple

from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC as MCAP_MAGIC
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from proto import foxglove_pb2 as fg
from proto import pcv_pb2 as pb

from allocator.wire import messages
from allocator.errors import PcvError
from allocator.wire.keys import vehicle_keys

log = logging.getLogger("pcv.record")

FORMAT_VERSION = "1"  #: ``pcv.recording`` ``format_version`` written here
METADATA_NAME = "pcv.recording"
EXPERIMENT_ATTACHMENT = "experiment.toml"
VEHICLE_ATTACHMENT = "vehicle.toml"
PROFILE = ""  # no ROS profile: plain protobuf channels
CHUNK_SIZE = 256 * 1024  #: [bytes] chunk size of compressed recordings
WORLD_FRAME = "world"  #: frame_id of the Foxglove poses (W)

#: key suffix -> message kind of :mod:`allocator.wire.messages`, in the order written
WIRE_TOPICS = {"encoders": "encoder_frame", "torques": "torque_command",
               "state": "allocator_state", "truth": "ground_truth", "trajectory": "trajectory"}
POSE_TOPICS = ("estimated_pose", "desired_pose", "truth_pose")  #: under ``foxglove/``
_PROTO_CLASSES = {"encoder_frame": pb.EncoderFrame, "torque_command": pb.TorqueCommand,
                  "allocator_state": pb.AllocatorState, "ground_truth": pb.GroundTruth,
                  "trajectory": pb.Trajectory, "pose": fg.PoseInFrame}
_STAMP_FIELD = {"encoder_frame": ("stamp", "seq"), "ground_truth": ("stamp", "seq"),
                "torque_command": ("frame_stamp", "frame_seq"),
                "allocator_state": ("frame_stamp", "frame_seq")}


class RecordingError(PcvError, ValueError):
    """A recording that cannot be written or read: not MCAP, no pcv messages, a
    missing attachment, a bad argument."""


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


def pose_message(stamp: float, pose) -> fg.PoseInFrame:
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

    def __init__(self, path: str | Path, vehicle: str, info: dict | None = None,
                 attachments: dict | None = None, compress: bool = False):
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
            self._file, chunk_size=CHUNK_SIZE,
            compression=CompressionType.ZSTD if compress else CompressionType.NONE,
            use_chunking=compress)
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
                    name, "protobuf",
                    build_file_descriptor_set(message_class).SerializeToString())
            channel = self._channels[suffix] = self._writer.register_channel(
                self.topics[suffix], "protobuf", schema, {"kind": kind})
        return channel

    def write(self, suffix: str, payload: bytes, stamp: float, sequence: int = 0,
              publish_time: int | None = None) -> None:
        """Write one payload on ``pcv/<vehicle>/<suffix>``.

        Args:
            suffix: a key of :data:`WIRE_TOPICS` or ``foxglove/<pose topic>``.
            payload: the serialized message.
            stamp: its plant-clock time [s], the log time.
            sequence: the frame seq (taken modulo 2^32).
            publish_time: [ns] when it was published (default: the log time).
        """
        log_time = nanoseconds(stamp)
        self.write_raw(suffix, WIRE_TOPICS.get(suffix, "pose"), payload, log_time,
                       log_time if publish_time is None else publish_time, sequence)

    def write_raw(self, suffix: str, kind: str, payload: bytes, log_time: int,
                  publish_time: int, sequence: int = 0) -> None:
        """Write a payload of message ``kind`` on ``pcv/<vehicle>/<suffix>`` (any
        suffix, e.g. ``replay/qp/torques``) with times in [ns]."""
        if suffix not in self.topics:
            self.topics[suffix] = f"{self.topics['encoders'].removesuffix('encoders')}{suffix}"
        self._writer.add_message(self._channel(suffix, kind), log_time, payload, publish_time,
                                 sequence & 0xFFFFFFFF)
        self.counts[suffix] += 1

    def write_value(self, suffix: str, value, stamp: float, sequence: int = 0) -> None:
        """Encode a library value (:func:`allocator.wire.messages.encode`) and write it on a
        wire topic (:data:`WIRE_TOPICS`)."""
        self.write(suffix, messages.encode(WIRE_TOPICS[suffix], value), stamp, sequence)

    def write_value_as(self, suffix: str, kind: str, value, stamp: float,
                       sequence: int = 0) -> None:
        """Encode a library value of message ``kind`` and write it on any suffix."""
        log_time = nanoseconds(stamp)
        self.write_raw(suffix, kind, messages.encode(kind, value), log_time, log_time, sequence)

    def write_pose(self, name: str, stamp: float, pose, sequence: int = 0,
                   publish_time: int | None = None) -> None:
        """Write a planar pose (x, y, psi) in W [m, m, rad] on ``foxglove/<name>``."""
        self.write(f"foxglove/{name}", pose_message(stamp, pose).SerializeToString(), stamp,
                   sequence, publish_time)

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

    def __exit__(self, *exc) -> None:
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
        raise RecordingError(f"{config}: not an experiment file with a 'vehicle' key "
                             f"({type(exc).__name__}: {exc})") from None
    vehicle_path = Path(vehicle_file)
    if not vehicle_path.is_absolute():
        vehicle_path = config.parent / vehicle_path
    attachments = {EXPERIMENT_ATTACHMENT: ("application/toml", text),
                   VEHICLE_ATTACHMENT: ("application/toml", _text_of(vehicle_path))}
    return attachments, {"config": str(config), "vehicle_file": str(vehicle_file)}


class RunRecorder:
    """Records an in-process run: the ``on_step`` hook of :func:`sim.experiment.run_mode`.

    Per control period it writes the frame fed to the controller, the command and
    state answering it, the truth of the next frame and the three poses, then
    flushes. :attr:`write_time` holds the wall time of each call [s].

    Args:
        experiment: a :class:`sim.experiment.Experiment` (only its attributes are used).
        mode: the controller mode of the run.
        path: the MCAP file.
        vehicle: vehicle id of the topics.
        compress: see :class:`RecordingWriter`.
    """

    def __init__(self, experiment, mode: str, path: str | Path, vehicle: str = "pcv-1",
                 compress: bool = False):
        attachments, info = config_attachments(experiment.path)
        period = experiment.plant_config.control_period
        info.update(source="inproc", mode=mode, solver=experiment.settings.solver,
                    control_period=repr(period), reference_clock="seq", seed=experiment.seed,
                    duration=repr(experiment.duration), experiment=experiment.name,
                    gains=json.dumps({"kp": list(map(float, experiment.settings.gains.kp)),
                                      "kd": list(map(float, experiment.settings.gains.kd))}))
        self.vehicle, self.mode, self.solver = vehicle, mode, experiment.settings.solver
        self.trajectory = experiment.trajectory
        self.writer = RecordingWriter(path, vehicle, info, attachments, compress)
        self.write_time: list[float] = []
        self._last_truth = None  # (stamp, pose) of the newest truth

    def __call__(self, k: int, frame, out, next_frame, truth) -> None:
        begin = time.perf_counter()
        write, vehicle = self.writer.write_value, self.vehicle
        if k == 0:
            write("trajectory", messages.TrajectoryUpdate.from_trajectory(self.trajectory, 0.0),
                  frame.stamp)
        seq, stamp = frame.seq, frame.stamp
        write("encoders", messages.EncoderFrame(vehicle, seq, stamp, frame.positions,
                                                frame.rates, frame.flags), stamp, seq)
        write("torques", messages.TorqueCommand.from_period(vehicle, seq, stamp, self.mode, out),
              stamp, seq)
        desired = out.pose + out.control.pose_error
        error = None
        if self._last_truth is not None and self._last_truth[0] == stamp:
            error = math.hypot(desired[0] - self._last_truth[1][0],
                               desired[1] - self._last_truth[1][1])
        write("state", messages.AllocatorState.from_period(
            vehicle, seq, stamp, self.mode, self.solver, out, tracking_error=error), stamp, seq)
        self.writer.write_pose("estimated_pose", stamp, out.pose, seq)
        self.writer.write_pose("desired_pose", stamp, desired, seq)
        write("truth", messages.GroundTruth(vehicle, next_frame.seq, next_frame.stamp, truth.pose,
                                            truth.twist, truth.contact_slip, truth.mu),
              next_frame.stamp, next_frame.seq)
        self.writer.write_pose("truth_pose", next_frame.stamp, truth.pose, next_frame.seq)
        self._last_truth = (next_frame.stamp, truth.pose)
        self.writer.flush()
        self.write_time.append(time.perf_counter() - begin)

    def close(self) -> None:
        self.writer.close()


def record_run(experiment, mode: str, path: str | Path, progress=None, compress: bool = False,
               vehicle: str = "pcv-1"):
    """Run ``mode`` of ``experiment`` in one process (:func:`sim.experiment.run_mode`)
    and record it to ``path``; returns the run's ``RunRecord`` (imports ``sim``)."""
    from sim.experiment import run_mode

    recorder = RunRecorder(experiment, mode, path, vehicle, compress)
    try:
        return run_mode(experiment, mode, progress, on_step=recorder)
    finally:
        recorder.close()


def mode_path(path: str | Path, mode: str, modes: Iterable[str]) -> Path:
    """The file of ``mode`` for ``--record FILE``: FILE itself for one mode, else
    ``<stem>-<mode><suffix>`` beside it."""
    path = Path(path)
    if len(list(modes)) == 1:
        return path
    return path.with_name(f"{path.stem}-{mode}{path.suffix or '.mcap'}")


# ---------------------------------------------------------------- reading


class RecordedMessage(NamedTuple):
    """One message of a recording.

    Attributes:
        topic: the MCAP topic (a Zenoh key); suffix: the part after ``pcv/<vehicle>/``.
        kind: the :mod:`allocator.wire.messages` kind, or ``"pose"``.
        log_time: [ns] plant clock; publish_time: [ns]; sequence: frame seq mod 2^32.
        data: the payload.
    """

    topic: str
    suffix: str
    kind: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes

    def value(self):
        """The checked library value (:func:`allocator.wire.messages.decode`).

        Raises:
            MessageError: the payload does not decode; RecordingError: a pose topic.
        """
        if self.kind == "pose":
            raise RecordingError(f"{self.topic}: a derived pose topic has no library value")
        return messages.decode(self.kind, self.data)


class Recording:
    """What :func:`read_recording` read.

    Attributes:
        path: the file; header: its MCAP ``Header``; info: the ``pcv.recording``
        metadata; metadata: every metadata record by name; attachments: name -> bytes;
        schemas: topic -> schema name; messages: every message in file order;
        complete: the footer was read; truncated: the file ended inside a record.
    """

    def __init__(self, path: Path):
        self.path = path
        self.header: Header | None = None
        self.metadata: dict[str, dict] = {}
        self.attachments: dict[str, bytes] = {}
        self.schemas: dict[str, str] = {}
        self.messages: list[RecordedMessage] = []
        self.complete = False
        self.truncated = False
        self._schema_records: dict[str, Schema] = {}
        self._channels: dict[str, Channel] = {}

    @property
    def info(self) -> dict:
        return self.metadata.get(METADATA_NAME, {})

    @property
    def vehicle(self) -> str:
        """The vehicle id (metadata, else the first topic's ``<vehicle>``)."""
        if "vehicle" in self.info:
            return self.info["vehicle"]
        for message in self.messages:
            return message.topic.split("/")[1]
        raise RecordingError(f"{self.path}: no pcv metadata and no messages")

    def topic(self, suffix: str) -> list[RecordedMessage]:
        """The messages on ``pcv/<vehicle>/<suffix>``, in file order."""
        return [m for m in self.messages if m.suffix == suffix]

    def values(self, suffix: str) -> list:
        """The checked library values on a wire topic (:meth:`RecordedMessage.value`)."""
        return [m.value() for m in self.topic(suffix)]

    def by_seq(self, suffix: str, seq_field: str = "frame_seq") -> dict:
        """Frame seq -> checked value on a wire topic (newest wins); messages that do
        not decode are left out."""
        values = {}
        for message in self.topic(suffix):
            try:
                value = message.value()
            except PcvError:
                continue
            values[getattr(value, seq_field)] = value
        return values

    def counts(self) -> dict[str, int]:
        """Messages per suffix."""
        return dict(Counter(m.suffix for m in self.messages))

    def decode_with_schema(self, message: RecordedMessage):
        """The message decoded with the schema embedded in the file (as a viewer does:
        a class built from the file's descriptors, not ``proto/``)."""
        if not hasattr(self, "_decoders"):
            self._decoders: dict[str, object] = {}
            self._factory = DecoderFactory()
        decoder = self._decoders.get(message.topic)
        if decoder is None:
            channel = self._channels[message.topic]
            decoder = self._decoders[message.topic] = self._factory.decoder_for(
                channel.message_encoding, self._schema_records[message.topic])
        return decoder(message.data)


def _suffix(topic: str) -> str:
    parts = topic.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == "pcv" else topic


def read_recording(path: str | Path) -> Recording:
    """Read every complete record of an MCAP file, finished or cut short.

    A file that ends inside a record (a killed recorder) yields the messages before
    it, with ``truncated`` True.

    Raises:
        RecordingError: no such file, or not an MCAP file.
    """
    path = Path(path)
    recording = Recording(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[Channel, str, str]] = {}
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open the recording: {exc}") from None
    with stream:
        reader = StreamReader(stream, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, Message):
                    channel, suffix, kind = channels[record.channel_id]
                    recording.messages.append(RecordedMessage(
                        channel.topic, suffix, kind, record.log_time, record.publish_time,
                        record.sequence, bytes(record.data)))
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    if record.id in channels:
                        continue  # repeated in the summary
                    suffix = _suffix(record.topic)
                    kind = record.metadata.get("kind", WIRE_TOPICS.get(suffix, "pose"))
                    channels[record.id] = (record, suffix, kind)
                    schema = schemas.get(record.schema_id)
                    if schema is not None:
                        recording.schemas[record.topic] = schema.name
                        recording._schema_records[record.topic] = schema
                    recording._channels[record.topic] = record
                elif isinstance(record, Header):
                    recording.header = record
                elif isinstance(record, Metadata):
                    recording.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    recording.attachments[record.name] = bytes(record.data)
                elif isinstance(record, Footer):
                    recording.complete = True
        except (McapError, KeyError, ValueError, EOFError, UnicodeDecodeError,
                struct.error) as exc:
            # a record cut short (inside a length or string field too), or garbage
            if not _has_magic(path):
                raise RecordingError(f"{path}: not an MCAP file ({type(exc).__name__}: "
                                     f"{exc})") from None
            recording.truncated = True
    return recording


def _has_magic(path: Path) -> bool:
    with path.open("rb") as stream:
        return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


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
    if not message.HasField(stamp) or not 0.0 <= getattr(message, stamp) <= messages.MAX_STAMP:
        return None  # also NaN
    return getattr(message, stamp), getattr(message, seq)


def _write_derived_poses(writer: RecordingWriter, kind: str, payload: bytes, stamp: float,
                         seq: int, received: int) -> None:
    """The Foxglove poses of a state (estimated, desired) or a truth payload."""
    if kind == "allocator_state":
        state = pb.AllocatorState.FromString(payload)
        pose, error = state.estimated_pose_in_world, state.pose_error_in_world
        writer.write_pose("estimated_pose", stamp, (pose.x, pose.y, pose.psi), seq, received)
        writer.write_pose("desired_pose", stamp, (pose.x + error.x, pose.y + error.y,
                                                  pose.psi + error.psi), seq, received)
    elif kind == "ground_truth":
        pose = pb.GroundTruth.FromString(payload).pose_in_world
        writer.write_pose("truth_pose", stamp, (pose.x, pose.y, pose.psi), seq, received)


class ZenohRecorder:
    """Subscribes to ``pcv/<vehicle>/**`` on an open Zenoh session and writes what
    arrives. The callback only enqueues; :meth:`run` writes, flushing after each batch.

    Attributes:
        skipped: count per reason of samples not written (another key, no stamp).
    """

    def __init__(self, session, writer: RecordingWriter):
        self.writer = writer
        self.prefix = writer.topics["encoders"].removesuffix("encoders")
        self.skipped: Counter[str] = Counter()
        self._inbox: queue.Queue = queue.Queue()
        self._last_stamp = 0.0
        inbox = self._inbox

        def callback(sample) -> None:  # on a Zenoh thread: enqueue only
            inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

        self._subscriber = session.declare_subscriber(f"{self.prefix}**", callback)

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
        if kind == "trajectory":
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

    def run(self, stop: threading.Event, duration: float | None = None,
            poll: float = 0.1) -> None:
        """Write until ``stop`` is set (or ``duration`` s of wall time passed)."""
        deadline = None if duration is None else time.monotonic() + duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            try:
                self._write(*self._inbox.get(timeout=poll))
            except queue.Empty:
                continue
            self._write_queued()

    def _write_queued(self) -> None:
        """Write every queued sample, then flush."""
        while not self._inbox.empty():
            self._write(*self._inbox.get_nowait())  # the only consumer: never empty here
        self.writer.flush()

    def close(self) -> None:
        """Undeclare the subscriber, write what is still queued (idempotent)."""
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        self._write_queued()


def record_zenoh(path: str | Path, vehicle: str, zenoh_config, stop: threading.Event,
                 duration: float | None = None, config: str | Path | None = None,
                 compress: bool = False, ready: threading.Event | None = None) -> RecordingWriter:
    """Record ``pcv/<vehicle>/**`` from a live network into ``path`` until ``stop``
    (or ``duration`` s of wall time). ``config``: the experiment file the nodes run,
    attached so that the recording can be replayed without it. ``ready`` is set once
    subscribed. Returns the closed writer (its ``counts``)."""
    import zenoh

    attachments, info = config_attachments(config) if config is not None else ({}, {})
    if config is not None:
        from allocator.config import read_toml
        from allocator.service.node import DEFAULT_CONTROL_PERIOD

        plant = read_toml(config).table("plant", required=False)
        info["control_period"] = repr(plant.positive("control_period", DEFAULT_CONTROL_PERIOD))
    info.update(source="zenoh", reference_clock="stamp")
    writer = RecordingWriter(path, vehicle, info, attachments, compress)
    try:
        with zenoh.open(zenoh_config) as session:
            recorder = ZenohRecorder(session, writer)
            log.info("recording %s** into %s", recorder.prefix, path)
            if ready is not None:
                ready.set()
            try:
                recorder.run(stop, duration)
            finally:
                recorder.close()
    finally:
        writer.close()
    summary = ", ".join(f"{k}: {n}" for k, n in sorted(writer.counts.items())) or "nothing"
    log.info("recorded %s: %s", path, summary)
    if recorder.skipped:
        log.warning("not recorded: %s", dict(recorder.skipped))
    return writer


# ---------------------------------------------------------------- pcv record


def add_record_arguments(parser) -> None:
    """The arguments of ``pcv record`` (the Zenoh ones are added by the CLI)."""
    parser.add_argument("file", help="the MCAP file to write")
    parser.add_argument("--config", metavar="CONFIG", help="the experiment file the nodes run, "
                        "attached so that `pcv replay` needs nothing else")
    parser.add_argument("--duration", type=float, help="stop after S s of wall time "
                        "(default: at SIGINT or SIGTERM)")
    parser.add_argument("--compress", action="store_true", help="zstd chunks: smaller, but a "
                        "killed recorder loses the open chunk")


def record_command(args, zenoh_config) -> int:
    """``pcv record``: record until SIGINT/SIGTERM or ``--duration``; print the counts."""
    from allocator.service.node import stop_on_signals

    if args.duration is not None and not args.duration > 0:
        raise RecordingError(f"--duration: must be > 0. Got: {args.duration}")
    stop = threading.Event()
    stop_on_signals(stop)
    writer = record_zenoh(args.file, args.vehicle, zenoh_config, stop, args.duration,
                          args.config, args.compress)
    counts = ", ".join(f"{suffix} {n}" for suffix, n in sorted(writer.counts.items()))
    print(f"{args.file}: {counts or 'no messages'}")
    return 0
