"""Conversion between the wire messages of ``pcv_proto/pcv.proto`` and the library's values.

Each message kind has a value type here, a NamedTuple of numpy arrays, strings
and numbers (trajectory segments are :mod:`allocator.control.trajectory` values, gains
:class:`~allocator.control.law.Gains`)::

    payload = encode(MessageKind.ENCODER_FRAME, frame)  # value -> bytes
    frame = decode("encoder_frame", payload)             # bytes -> value (a kind's name works)

:func:`to_message` and :func:`from_message` do the same with the protobuf objects.

=================== ====================== ==========================================
kind                value                  message
=================== ====================== ==========================================
``encoder_frame``   :class:`EncoderFrame`  ``pcv.v1.EncoderFrame`` (plant -> allocator)
``ground_truth``    :class:`GroundTruth`   ``pcv.v1.GroundTruth`` (plant -> evaluator)
``torque_command``  :class:`TorqueCommand` ``pcv.v1.TorqueCommand`` (allocator -> plant)
``trajectory``      :class:`TrajectoryUpdate` ``pcv.v1.Trajectory`` (client -> allocator)
``allocator_state`` :class:`AllocatorState` ``pcv.v1.AllocatorState`` (one period; recordings)
``allocator_states`` :class:`AllocatorStates` ``pcv.v1.AllocatorStates`` (allocator -> clients)
``mode_request``    :class:`ModeRequest`   ``pcv.v1.ModeRequest`` (client -> allocator)
``mode_reply``      :class:`ModeReply`     ``pcv.v1.ModeReply`` (allocator -> client)
=================== ====================== ==========================================

The proto's enums map 1:1 (but for ``*_UNSPECIFIED``), by name, to the library's
StrEnums ``AllocationStatus``, ``TrajectoryAction`` and ``Turn`` (:data:`ENUMS`); the
reader returns their members (and :class:`ControllerMode` members for a ``mode``), the
writer takes members or their values.

The reader checks everything it returns: the schema version, that required fields
are present, array sizes, finiteness, ranges, names, and trajectory segments by the
same rules as a config file. A failure raises :class:`~allocator.errors.MessageError`
``"<kind>: <field>: <reason>"``, e.g. ``"encoder_frame: positions: must have 8
values. Got: 7"``; :func:`decode` raises nothing else, whatever the bytes.
:func:`encode` runs the reader's checks on the message it built, so a writer cannot
send what a reader would reject. The contract: docs/messages.md.

This module imports protobuf, numpy and the allocator; never Zenoh.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal, NamedTuple, TypeAlias, cast, overload

import numpy as np
from google.protobuf.message import DecodeError, Message

from allocator.errors import InputError, MessageError
from allocator.wire.fast_codec import FAST_DECODE, FAST_ENCODE
from allocator.wire.fields import (
    _STATUS,
    _bools,
    _checked_bools,
    _checked_floats,
    _checked_pose,
    _checked_twist,
    _fail,
    _floats,
    _gains,
    _gains_message,
    _mode,
    _name,
    _number,
    _optional_mode,
    _optional_name,
    _pose,
    _present,
    _stamp,
    _twist,
)
from allocator.wire.kinds import MessageKind
from allocator.wire.trajectory_codec import _trajectory_message, _trajectory_value
from allocator.wire.values import (
    MAX_STATES,
    SCHEMA_VERSION,
    SUPPORTED_VERSIONS,
    AllocatorState,
    AllocatorStates,
    DriverFlags,
    EncoderFrame,
    GroundTruth,
    ModeReply,
    ModeRequest,
    PeriodTimings,
    TorqueCommand,
    TrajectoryUpdate,
)
from pcv_proto import pcv_pb2 as pb

# ---------------------------------------------------------------- encoder frame, truth


#: (field, name in errors) of the DriverFlags message's fields
_FLAG_FIELDS = tuple((name, f"flags.{name}") for name in DriverFlags._fields)


def _encoder_frame_message(value: EncoderFrame) -> pb.EncoderFrame:
    flags = value.flags
    message = pb.EncoderFrame(
        vehicle=value.vehicle,
        seq=value.seq,
        stamp=value.stamp,
        positions=_checked_floats("positions", value.positions, 8),
        rates=_checked_floats("rates", value.rates, 8),
        flags=pb.DriverFlags(
            saturated=_checked_bools("flags.saturated", flags.saturated, 8),
            back_emf_limited=_checked_bools("flags.back_emf_limited", flags.back_emf_limited, 8),
            watchdog_tripped=_checked_bools("flags.watchdog_tripped", flags.watchdog_tripped, 8),
        ),
    )
    _name("vehicle", message.vehicle)
    _stamp(message, "stamp")
    return message


def _encoder_frame_value(message: pb.EncoderFrame) -> EncoderFrame:
    flags = _present(message, "flags")
    return EncoderFrame(
        _name("vehicle", message.vehicle),
        _present(message, "seq"),
        _stamp(message, "stamp"),
        _floats("positions", message.positions, 8),
        _floats("rates", message.rates, 8),
        DriverFlags(*(_bools(label, getattr(flags, name), 8) for name, label in _FLAG_FIELDS)),
    )


def _ground_truth_message(value: GroundTruth) -> pb.GroundTruth:
    contact_slip = np.asarray(value.contact_slip, dtype=float)
    if contact_slip.shape != (4, 2):
        raise ValueError(f"contact_slip: must have shape (4, 2). Got: {contact_slip.shape}")
    message = pb.GroundTruth(
        vehicle=value.vehicle,
        seq=value.seq,
        stamp=value.stamp,
        pose_in_world=_checked_pose("pose_in_world", value.pose),
        twist_in_body=_checked_twist("twist_in_body", value.twist),
        contact_slip_longitudinal=_checked_floats(
            "contact_slip_longitudinal", contact_slip[:, 0], 4
        ),
        contact_slip_lateral=_checked_floats("contact_slip_lateral", contact_slip[:, 1], 4),
        mu=_checked_floats("mu", value.mu, 4, low=0.0),
    )
    _name("vehicle", message.vehicle)
    _stamp(message, "stamp")
    return message


def _ground_truth_value(message: pb.GroundTruth) -> GroundTruth:
    return GroundTruth(
        _name("vehicle", message.vehicle),
        _present(message, "seq"),
        _stamp(message, "stamp"),
        _pose(message, "pose_in_world"),
        _twist(message, "twist_in_body"),
        np.column_stack(
            [
                _floats("contact_slip_longitudinal", message.contact_slip_longitudinal, 4),
                _floats("contact_slip_lateral", message.contact_slip_lateral, 4),
            ]
        ),
        _floats("mu", message.mu, 4, low=0.0),
    )


# ---------------------------------------------------------------- torque command


def _torque_command_message(value: TorqueCommand) -> pb.TorqueCommand:
    message = pb.TorqueCommand(
        vehicle=value.vehicle,
        frame_seq=value.frame_seq,
        frame_stamp=value.frame_stamp,
        torques=_checked_floats("torques", value.torques, 8),
        mode=value.mode,
        status=_STATUS.write("status", value.status),
        fallback_reason=value.fallback_reason,
    )
    _name("vehicle", message.vehicle)
    _stamp(message, "frame_stamp")
    _mode("mode", message.mode)
    return message


def _torque_command_value(message: pb.TorqueCommand) -> TorqueCommand:
    return TorqueCommand(
        _name("vehicle", message.vehicle),
        _present(message, "frame_seq"),
        _stamp(message, "frame_stamp"),
        _floats("torques", message.torques, 8),
        _mode("mode", message.mode),
        _STATUS.read("status", message.status),
        message.fallback_reason,
    )


# ---------------------------------------------------------------- allocator state


#: (field, name in errors) of the PeriodTimings message's fields
_TIMING_FIELDS = tuple((name, f"timings.{name}") for name in PeriodTimings._fields)


def _allocator_state_message(value: AllocatorState) -> pb.AllocatorState:
    timings = value.timings
    message = pb.AllocatorState(
        vehicle=value.vehicle,
        frame_seq=value.frame_seq,
        frame_stamp=value.frame_stamp,
        mode=value.mode,
        solver=value.solver,
        estimated_pose_in_world=_checked_pose("estimated_pose_in_world", value.pose),
        estimated_twist_in_body=_checked_twist("estimated_twist_in_body", value.twist),
        slip=_checked_floats("slip", value.slip, 8),
        subset=_checked_bools("subset", value.subset, 8),
        consensus=bool(value.consensus),
        pose_error_in_world=_checked_pose("pose_error_in_world", value.pose_error),
        status=_STATUS.write("status", value.status),
        fallback_reason=value.fallback_reason,
        iterations=value.iterations,
        solve_time=value.solve_time,
        residual=value.residual,
        timings=pb.PeriodTimings(
            compute=timings.compute,
            latency=timings.latency,
            frame_interval=timings.frame_interval,
        ),
    )
    if value.tracking_error is not None:
        message.tracking_error = value.tracking_error
        _number("tracking_error", message.tracking_error, low=0.0)
    if value.mu_estimate is not None:
        message.mu_estimate.extend(_checked_floats("mu_estimate", value.mu_estimate, 4, low=0.0))
    _name("vehicle", message.vehicle)
    _stamp(message, "frame_stamp")
    _mode("mode", message.mode)
    _name("solver", message.solver)
    _number("solve_time", message.solve_time, low=0.0)
    _number("residual", message.residual, low=0.0)
    written = message.timings
    for name, label in _TIMING_FIELDS:
        _number(label, getattr(written, name), low=0.0)
    return message


def _allocator_state_value(message: pb.AllocatorState) -> AllocatorState:
    timings = _present(message, "timings")
    return AllocatorState(
        _name("vehicle", message.vehicle),
        _present(message, "frame_seq"),
        _stamp(message, "frame_stamp"),
        _mode("mode", message.mode),
        _name("solver", message.solver),
        _pose(message, "estimated_pose_in_world"),
        _twist(message, "estimated_twist_in_body"),
        _floats("slip", message.slip, 8),
        _bools("subset", message.subset, 8),
        message.consensus,
        _pose(message, "pose_error_in_world"),
        (
            _number("tracking_error", message.tracking_error, low=0.0)
            if message.HasField("tracking_error")
            else None
        ),
        _STATUS.read("status", message.status),
        message.fallback_reason,
        message.iterations,
        _number("solve_time", message.solve_time, low=0.0),
        _number("residual", message.residual, low=0.0),
        PeriodTimings(
            *(_number(label, getattr(timings, name), low=0.0) for name, label in _TIMING_FIELDS)
        ),
        _floats("mu_estimate", message.mu_estimate, 4, low=0.0) if message.mu_estimate else None,
    )


def _version_error(version: int) -> str:
    """Why a ``schema_version`` not in :data:`SUPPORTED_VERSIONS` is rejected."""
    if version == 0:
        return "missing (a payload cut short, or another message)"
    return (
        f"unsupported version {version}; this reader knows "
        f"{', '.join(map(str, SUPPORTED_VERSIONS))}"
    )


def _state_count(count: int) -> None:
    if count == 0:
        raise _fail("states", "missing")
    if count > MAX_STATES:
        raise _fail("states", f"must have at most {MAX_STATES} states. Got: {count}")


def _allocator_states_message(value: AllocatorStates) -> pb.AllocatorStates:
    states = tuple(value.states)
    _state_count(len(states))
    message = pb.AllocatorStates()
    vehicle = None
    for i, state in enumerate(states):
        try:
            item = _allocator_state_message(state)
        except (MessageError, InputError) as exc:
            raise MessageError(f"states[{i}].{exc}") from None
        if vehicle is None:
            vehicle = item.vehicle
        elif item.vehicle != vehicle:
            raise _fail(
                f"states[{i}].vehicle", f"must be {vehicle!r}, the batch's. Got: {item.vehicle!r}"
            )
        item.schema_version = SCHEMA_VERSION
        message.states.append(item)
    return message


def _allocator_states_value(message: pb.AllocatorStates) -> AllocatorStates:
    items = message.states
    _state_count(len(items))
    states: list[AllocatorState] = []
    for i, item in enumerate(items):
        if item.schema_version not in SUPPORTED_VERSIONS:
            raise _fail(f"states[{i}].schema_version", _version_error(item.schema_version))
        try:
            state = _allocator_state_value(item)
        except (MessageError, InputError) as exc:
            raise MessageError(f"states[{i}].{exc}") from None
        if i and state.vehicle != states[0].vehicle:
            raise _fail(
                f"states[{i}].vehicle",
                f"must be {states[0].vehicle!r}, the batch's. Got: {state.vehicle!r}",
            )
        states.append(state)
    return AllocatorStates(tuple(states))


#: the tag of ``AllocatorStates.states`` (field 1, length-delimited) and the payload's
#: last field, ``schema_version`` (field 100, varint) = :data:`SCHEMA_VERSION`
_STATES_TAG, _STATES_VERSION = b"\x0a", b"\xa0\x06" + bytes([SCHEMA_VERSION])


def _varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def join_states(payloads: list[bytes]) -> bytes:
    """The ``allocator_states`` payload of states already encoded (each an
    ``encode("allocator_state", ...)`` payload, in order): the bytes
    ``encode("allocator_states", AllocatorStates(states))`` writes, without building
    the messages again (the allocator node encodes each period's state as it answers,
    and sends them together; tests/wire/test_state_batch.py holds the two equal). The
    states are trusted to be of one vehicle (the writer's own).

    Raises:
        MessageError: no payload, or more than :data:`MAX_STATES`.
    """
    try:
        _state_count(len(payloads))
    except MessageError as exc:
        raise MessageError(f"{MessageKind.ALLOCATOR_STATES}: {exc}") from None
    parts: list[bytes] = []
    for payload in payloads:
        parts += (_STATES_TAG, _varint(len(payload)), payload)
    parts.append(_STATES_VERSION)
    return b"".join(parts)


# ---------------------------------------------------------------- mode request and reply


def _mode_request_message(value: ModeRequest) -> pb.ModeRequest:
    message = pb.ModeRequest(mode=value.mode or "", solver=value.solver or "")
    if value.gains is not None:
        message.gains.CopyFrom(_gains_message(value.gains))
    return message


def _mode_request_value(message: pb.ModeRequest) -> ModeRequest:
    return ModeRequest(
        _optional_mode("mode", message.mode),
        _optional_name("solver", message.solver),
        _gains(message, "gains") if message.HasField("gains") else None,
    )


def _mode_reply_message(value: ModeReply) -> pb.ModeReply:
    return pb.ModeReply(
        accepted=value.accepted,
        reason=value.reason,
        mode=value.mode,
        solver=value.solver,
        gains=_gains_message(value.gains),
    )


def _mode_reply_value(message: pb.ModeReply) -> ModeReply:
    return ModeReply(
        message.accepted,
        message.reason,
        _mode("mode", message.mode),
        _name("solver", message.solver),
        _gains(message, "gains"),
    )


# ---------------------------------------------------------------- registry and entry points


class _Codec(NamedTuple):
    type: type[Message]
    to_message: Callable[[Any], Message]
    from_message: Callable[[Any], WireValue]
    #: ``to_message`` checks what it writes by the reader's rules (the per-period kinds:
    #: cheaper than re-reading the message); otherwise :func:`to_message` re-reads it
    checks_written: bool = False


#: a library value of a message kind (module docstring's table)
WireValue: TypeAlias = (
    EncoderFrame
    | GroundTruth
    | TorqueCommand
    | TrajectoryUpdate
    | AllocatorState
    | AllocatorStates
    | ModeRequest
    | ModeReply
)

_CODECS: dict[MessageKind, _Codec] = {
    MessageKind.ENCODER_FRAME: _Codec(
        pb.EncoderFrame, _encoder_frame_message, _encoder_frame_value, checks_written=True
    ),
    MessageKind.GROUND_TRUTH: _Codec(
        pb.GroundTruth, _ground_truth_message, _ground_truth_value, checks_written=True
    ),
    MessageKind.TORQUE_COMMAND: _Codec(
        pb.TorqueCommand, _torque_command_message, _torque_command_value, checks_written=True
    ),
    MessageKind.TRAJECTORY: _Codec(pb.Trajectory, _trajectory_message, _trajectory_value),
    MessageKind.ALLOCATOR_STATE: _Codec(
        pb.AllocatorState, _allocator_state_message, _allocator_state_value, checks_written=True
    ),
    MessageKind.ALLOCATOR_STATES: _Codec(
        pb.AllocatorStates, _allocator_states_message, _allocator_states_value, checks_written=True
    ),
    MessageKind.MODE_REQUEST: _Codec(pb.ModeRequest, _mode_request_message, _mode_request_value),
    MessageKind.MODE_REPLY: _Codec(pb.ModeReply, _mode_reply_message, _mode_reply_value),
}
#: the message kinds (:class:`MessageKind` members), in the order of the module docstring's table
KINDS = tuple(_CODECS)
#: [bytes] the largest payload :func:`decode` reads, per kind: several times the largest
#: valid message of the fixed-size kinds (an encoder frame is at most ~260 B; a
#: command's or state's fallback reason and a reply's reason are short texts), and
#: room for 10,000-point waypoint segments in a trajectory. Larger is rejected before
#: parsing.
MAX_PAYLOAD_BYTES: dict[MessageKind, int] = {
    MessageKind.ENCODER_FRAME: 1024,
    MessageKind.GROUND_TRUTH: 1024,
    MessageKind.TORQUE_COMMAND: 64 * 1024,
    MessageKind.TRAJECTORY: 16 * 1024 * 1024,
    MessageKind.ALLOCATOR_STATE: 64 * 1024,
    MessageKind.ALLOCATOR_STATES: 4 * 1024 * 1024,  # up to MAX_STATES states
    MessageKind.MODE_REQUEST: 64 * 1024,
    MessageKind.MODE_REPLY: 64 * 1024,
}


def _codec(kind: MessageKind | str) -> _Codec:
    # a str looks a kind up by value (StrEnum members hash and compare as their value)
    codec = _CODECS.get(cast(MessageKind, kind)) if isinstance(kind, str) else None
    if codec is None:
        raise MessageError(f"unknown message kind {kind!r}; one of {', '.join(KINDS)}")
    return codec


# the value type of a literal kind; Any for a kind known only at run time
@overload
def from_message(
    kind: Literal[MessageKind.ENCODER_FRAME, "encoder_frame"], message: Message
) -> EncoderFrame: ...
@overload
def from_message(
    kind: Literal[MessageKind.GROUND_TRUTH, "ground_truth"], message: Message
) -> GroundTruth: ...
@overload
def from_message(
    kind: Literal[MessageKind.TORQUE_COMMAND, "torque_command"], message: Message
) -> TorqueCommand: ...
@overload
def from_message(
    kind: Literal[MessageKind.TRAJECTORY, "trajectory"], message: Message
) -> TrajectoryUpdate: ...
@overload
def from_message(
    kind: Literal[MessageKind.ALLOCATOR_STATE, "allocator_state"], message: Message
) -> AllocatorState: ...
@overload
def from_message(
    kind: Literal[MessageKind.ALLOCATOR_STATES, "allocator_states"], message: Message
) -> AllocatorStates: ...
@overload
def from_message(
    kind: Literal[MessageKind.MODE_REQUEST, "mode_request"], message: Message
) -> ModeRequest: ...
@overload
def from_message(
    kind: Literal[MessageKind.MODE_REPLY, "mode_reply"], message: Message
) -> ModeReply: ...
@overload
def from_message(kind: MessageKind | str, message: Message) -> Any: ...
def from_message(kind: MessageKind | str, message: Message) -> WireValue:
    """The library value of a parsed message, checked (module docstring).

    Raises:
        MessageError: ``"<kind>: <field>: <reason>"``.
    """
    codec = _codec(kind)
    if type(message) is not codec.type:
        raise MessageError(
            f"{kind}: expected a {codec.type.DESCRIPTOR.full_name}. Got: {type(message).__name__}"
        )
    version: int = getattr(message, "schema_version", 0)  # every pcv.v1 message has one
    if version not in SUPPORTED_VERSIONS:
        raise MessageError(f"{kind}: schema_version: {_version_error(version)}")
    try:
        return codec.from_message(message)
    except MessageError as exc:
        raise MessageError(f"{kind}: {exc}") from None
    except InputError as exc:  # a library value's own check, e.g. Gains >= 0
        raise MessageError(f"{kind}: {exc}") from None
    except Exception as exc:  # a guard: a reader bug must not escape as another type
        raise MessageError(
            f"{kind}: could not read the message ({type(exc).__name__}: {exc})"
        ) from exc


def to_message(kind: MessageKind | str, value: WireValue) -> Message:
    """The message of a library value, checked by the reader's rules.

    Raises:
        MessageError: ``value`` is malformed or would not pass :func:`from_message`.
    """
    codec = _codec(kind)
    try:
        message = codec.to_message(value)
    except (MessageError, InputError) as exc:  # a written value the reader would reject
        raise MessageError(f"{kind}: {exc}") from None
    except (TypeError, ValueError, AttributeError, IndexError) as exc:
        raise MessageError(f"{kind}: cannot encode {type(value).__name__}: {exc}") from None
    message.schema_version = SCHEMA_VERSION  # type: ignore[attr-defined]  # every pcv.v1 message has one
    if not codec.checks_written:
        from_message(kind, message)
    return message


def encode(kind: MessageKind | str, value: WireValue) -> bytes:
    """Serialize a library value (:func:`to_message`) to a payload (an encoder frame or
    a torque command of the usual kind in one compiled call:
    :mod:`allocator.wire.fast_codec`, the same bytes)."""
    fast = FAST_ENCODE.get(cast(MessageKind, kind)) if isinstance(kind, str) else None
    if fast is not None and (payload := fast(value)) is not None:
        return payload
    return to_message(kind, value).SerializeToString()


@overload
def decode(
    kind: Literal[MessageKind.ENCODER_FRAME, "encoder_frame"], payload: bytes
) -> EncoderFrame: ...
@overload
def decode(
    kind: Literal[MessageKind.GROUND_TRUTH, "ground_truth"], payload: bytes
) -> GroundTruth: ...
@overload
def decode(
    kind: Literal[MessageKind.TORQUE_COMMAND, "torque_command"], payload: bytes
) -> TorqueCommand: ...
@overload
def decode(
    kind: Literal[MessageKind.TRAJECTORY, "trajectory"], payload: bytes
) -> TrajectoryUpdate: ...
@overload
def decode(
    kind: Literal[MessageKind.ALLOCATOR_STATE, "allocator_state"], payload: bytes
) -> AllocatorState: ...
@overload
def decode(
    kind: Literal[MessageKind.ALLOCATOR_STATES, "allocator_states"], payload: bytes
) -> AllocatorStates: ...
@overload
def decode(
    kind: Literal[MessageKind.MODE_REQUEST, "mode_request"], payload: bytes
) -> ModeRequest: ...
@overload
def decode(kind: Literal[MessageKind.MODE_REPLY, "mode_reply"], payload: bytes) -> ModeReply: ...
@overload
def decode(kind: MessageKind | str, payload: bytes) -> Any: ...
def decode(kind: MessageKind | str, payload: bytes) -> WireValue:
    """The checked library value of a payload.

    Raises:
        MessageError: and nothing else: unknown kind, not bytes, a payload over
            :data:`MAX_PAYLOAD_BYTES`, truncated or garbage bytes, wrong schema version,
            missing fields, wrong sizes, non-finite or out-of-range values.
    """
    fast = FAST_DECODE.get(cast(MessageKind, kind)) if isinstance(kind, str) else None
    if fast is not None and (value := fast(payload)) is not None:
        return value  # a canonical valid payload (allocator.wire.fast_codec): the same value
    codec = _codec(kind)
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError(f"{kind}: payload must be bytes. Got: {type(payload).__name__}")
    limit = MAX_PAYLOAD_BYTES[cast(MessageKind, kind)]
    if len(payload) > limit:
        raise MessageError(f"{kind}: payload of {len(payload)} bytes, at most {limit}")
    message = codec.type()
    try:
        message.ParseFromString(bytes(payload))
    except DecodeError as exc:
        raise MessageError(
            f"{kind}: truncated or not a {codec.type.DESCRIPTOR.full_name} ({exc})"
        ) from None
    return from_message(kind, message)
