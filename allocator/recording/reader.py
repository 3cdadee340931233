"""Reading a recording back: every complete record of a (possibly truncated) MCAP file,
and the run record of its states and truths (:func:`record_of_recording`)."""

from __future__ import annotations

import logging
import struct
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from allocator import wire
from allocator.errors import PcvError, RecordingError
from allocator.evaluation.metrics import contact_slip_speed
from allocator.evaluation.run_record import RunRecord, record_of_states
from allocator.extras import needs_extra

with needs_extra("record", "allocator.recording (MCAP recordings)"):
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import MCAP0_MAGIC as MCAP_MAGIC
    from mcap_protobuf.decoder import DecoderFactory


from allocator.recording.writer import METADATA_NAME, WIRE_TOPICS

log = logging.getLogger("pcv.record")

# ---------------------------------------------------------------- reading


class RecordedMessage(NamedTuple):
    """One message of a recording.

    Attributes:
        topic: the MCAP topic (a Zenoh key); suffix: the part after ``pcv/<vehicle>/``.
        kind: the :mod:`allocator.wire.codec` kind, or ``"pose"``.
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

    def value(self) -> Any:
        """The checked library value (:func:`allocator.wire.codec.decode`).

        Raises:
            MessageError: the payload does not decode; RecordingError: a pose topic.
        """
        if self.kind == "pose":
            raise RecordingError(f"{self.topic}: a derived pose topic has no library value")
        return wire.decode(self.kind, self.data)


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

    def decode_with_schema(self, message: RecordedMessage) -> Any:
        """The message decoded with the schema embedded in the file (as a viewer does:
        a class built from the file's descriptors, not ``pcv_proto/``)."""
        if not hasattr(self, "_decoders"):
            self._decoders: dict[str, Callable[[bytes], Any]] = {}
            self._factory = DecoderFactory()
        decoder = self._decoders.get(message.topic)
        if decoder is None:
            channel = self._channels[message.topic]
            decoder = self._factory.decoder_for(
                channel.message_encoding, self._schema_records[message.topic]
            )
            if decoder is None:  # not a protobuf channel (another tool's file)
                raise RecordingError(
                    f"{message.topic}: no decoder for encoding {channel.message_encoding!r}"
                )
            self._decoders[message.topic] = decoder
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
                    recording.messages.append(
                        RecordedMessage(
                            channel.topic,
                            suffix,
                            kind,
                            record.log_time,
                            record.publish_time,
                            record.sequence,
                            bytes(record.data),
                        )
                    )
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
        except (McapError, KeyError, ValueError, EOFError, UnicodeDecodeError, struct.error) as exc:
            # a record cut short (inside a length or string field too), or garbage
            if not _has_magic(path):
                raise RecordingError(
                    f"{path}: not an MCAP file ({type(exc).__name__}: {exc})"
                ) from None
            recording.truncated = True
    return recording


def _has_magic(path: Path) -> bool:
    with path.open("rb") as stream:
        return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


# ---------------------------------------------------------------- the run of a recording


def recorded_mode(recording: Recording) -> str | None:
    """The mode the recording was made in: its metadata, else its first command's."""
    mode = recording.info.get("mode")
    if mode:
        return mode
    for message in recording.topic("torques"):
        try:
            return message.value().mode
        except PcvError:
            continue
    return None


def record_of_recording(recording: Recording, require_truth: bool = False) -> RunRecord:
    """The :class:`~allocator.evaluation.run_record.RunRecord` of a recording: one row per
    frame with an allocator ``state``, and a ``truth`` when the recording has truths.

    The rows are the frames with both a state and a truth of the same seq; if no
    frame has both (a real vehicle records no truth), every frame with a state, and
    the record has no truth (``actual``, ``contact_slip`` and ``error`` None). Per
    row: time = the frame stamp [s]; estimated = the state's pose; desired = the
    estimated pose plus the state's pose error (both in W); slip, subset, solve time
    and status from the state; torques from the recorded command answering the frame
    (NaN where none); actual and contact slip speed from the truth. ``wall`` is None.

    Raises:
        RecordingError: no state at all, or (``require_truth``) no frame with both.
    """
    states = recording.by_seq("state")
    truths = recording.by_seq("truth", "seq")
    seqs = sorted(states.keys() & truths.keys())
    if not seqs and (require_truth or not states):
        raise RecordingError(
            f"{recording.path}: no frame with both a state ({len(states)}) and "
            f"a truth ({len(truths)}); the figures need both"
            if require_truth
            else f"{recording.path}: no allocator state recorded"
        )
    with_truth = bool(seqs)
    seqs = seqs or sorted(states)
    rows = [states[k] for k in seqs]
    commands = recording.by_seq("torques")
    nan8 = np.full(8, np.nan)
    actual = contact_slip = mu_true = None
    if with_truth:
        actual = np.array([truths[k].pose for k in seqs])
        contact_slip = np.array([contact_slip_speed(truths[k].contact_slip) for k in seqs])
        mu_true = np.array([truths[k].mu for k in seqs]).reshape(-1, 4)
    return record_of_states(
        recorded_mode(recording) or rows[0].mode,
        np.array([s.frame_stamp for s in rows]),
        rows,
        np.array([commands[k].torques if k in commands else nan8 for k in seqs]),
        actual=actual,
        contact_slip=contact_slip,
        mu_true=mu_true,
    )
