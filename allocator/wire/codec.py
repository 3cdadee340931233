"""Conversion between the wire messages of ``proto/pcv.proto`` and the library's values.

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
``allocator_state`` :class:`AllocatorState` ``pcv.v1.AllocatorState`` (allocator -> clients)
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

import math
from collections.abc import Callable
from dataclasses import replace
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from google.protobuf.message import DecodeError, Message

from allocator.allocation.result import AllocationStatus
from allocator.config import Table
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.control.reference import Gains
from allocator.control.trajectory import (
    Circle,
    Hold,
    Line,
    Sine,
    Turn,
    Waypoints,
    trajectory_from_table,
)
from allocator.errors import ConfigError, InputError, MessageError
from allocator.validation import NAME_PATTERN, as_float_list, as_number
from allocator.wire.kinds import MessageKind
from allocator.wire.values import (
    MAX_STAMP,
    SCHEMA_VERSION,
    SUPPORTED_VERSIONS,
    AllocatorState,
    DriverFlags,
    EncoderFrame,
    GroundTruth,
    ModeReply,
    ModeRequest,
    PeriodTimings,
    TorqueCommand,
    TrajectoryAction,
    TrajectoryUpdate,
)
from proto import pcv_pb2 as pb

# ---------------------------------------------------------------- reading helpers
# Each raises MessageError("<field>: <reason>"), or the InputError of a shared
# validator (allocator.validation), same text; from_message prefixes the kind.


def _fail(field: str, reason: str) -> MessageError:
    return MessageError(f"{field}: {reason}")


def _present(message: Message, field: str):
    """The value of a field with presence (message or ``optional`` scalar)."""
    if not message.HasField(field):
        raise _fail(field, "missing")
    return getattr(message, field)


def _number(field: str, value: float, low: float | None = None, high: float | None = None) -> float:
    """A finite scalar field (:func:`allocator.validation.as_number`; its InputError
    becomes a MessageError in :func:`from_message`)."""
    return as_number(field, value, low=low, high=high)


def _floats(field: str, values, size: int, low: float | None = None) -> np.ndarray:
    """A repeated double as a finite (size,) array, entries >= ``low`` if set
    (:func:`allocator.validation.as_float_list`)."""
    return np.array(as_float_list(field, values[:], size, low))


def _bools(field: str, values, size: int) -> np.ndarray:
    values = values[:]
    if len(values) != size:
        raise _fail(field, f"must have {size} values. Got: {len(values)}")
    return np.array(values, dtype=bool)


def _triple(message: Message, field: str, names: tuple[str, str, str]) -> np.ndarray:
    """A Pose2D or Twist2D field as a finite (3,) array."""
    value = _present(message, field)
    return np.array([_number(f"{field}.{name}", getattr(value, name)) for name in names])


def _pose(message: Message, field: str) -> np.ndarray:
    return _triple(message, field, ("x", "y", "psi"))


def _twist(message: Message, field: str) -> np.ndarray:
    return _triple(message, field, ("vx", "vy", "wz"))


def _stamp(message: Message, field: str) -> float:
    stamp = _number(field, _present(message, field), low=0.0)
    if stamp > MAX_STAMP:  # the bound shown as 1e+10
        raise _fail(field, f"must be <= {MAX_STAMP:g}. Got: {stamp!r}")
    return stamp


def _name(field: str, value: str, choices: tuple[str, ...] | None = None) -> str:
    """A non-empty id: one of ``choices``, or matching :data:`NAME_PATTERN`."""
    if not value:
        raise _fail(field, "missing")
    if choices is not None and value not in choices:
        raise _fail(field, f"must be one of {', '.join(choices)}. Got: {value!r}")
    if choices is None and not NAME_PATTERN.fullmatch(value):
        raise _fail(field, f"must match {NAME_PATTERN.pattern}. Got: {value!r}")
    return value


def _optional_name(field: str, value: str, choices: tuple[str, ...] | None = None) -> str | None:
    return _name(field, value, choices) if value else None


def _mode(field: str, value: str) -> ControllerMode:
    return ControllerMode(_name(field, value, CONTROLLER_MODES))


def _optional_mode(field: str, value: str) -> ControllerMode | None:
    return _mode(field, value) if value else None


def _gains(message: Message, field: str) -> Gains:
    value = _present(message, field)
    return Gains(_floats(f"{field}.kp", value.kp, 3), _floats(f"{field}.kd", value.kd, 3))


class EnumMapping:
    """A library :class:`~enum.StrEnum` and the protobuf enum it maps to 1:1: member
    ``NAME`` is proto value ``<prefix>NAME``; ``<prefix>UNSPECIFIED`` (0) has no member.

    Attributes:
        library: the StrEnum; proto: the protobuf enum's wrapper (``pcv_pb2.<Enum>``).
        to_proto: member -> proto number; from_proto: proto number -> member.

    Raises:
        ValueError: the two are not 1:1 (checked when the mapping is built).
    """

    def __init__(self, library: type[StrEnum], proto, prefix: str):
        self.library, self.proto, self.prefix = library, proto, prefix
        names = {f"{prefix}{member.name}" for member in library}
        mapped = set(proto.keys()) - {f"{prefix}UNSPECIFIED"}
        if names != mapped:
            raise ValueError(
                f"{library.__name__} and {proto.DESCRIPTOR.full_name} differ: "
                f"{sorted(names ^ mapped)}"
            )
        self.to_proto = {member: proto.Value(f"{prefix}{member.name}") for member in library}
        self.from_proto = {number: member for member, number in self.to_proto.items()}

    def read(self, field: str, number: int) -> StrEnum:
        if number not in self.from_proto:
            shown = "missing" if number == 0 else f"unknown value {number}"
            raise _fail(field, f"{shown}; must be one of {', '.join(self.to_proto)}")
        return self.from_proto[number]

    def write(self, field: str, member: StrEnum | str) -> int:
        """The proto number of ``member`` (a member or its value)."""
        number = self.to_proto.get(member) if isinstance(member, str) else None
        if number is None:
            raise ValueError(f"{field}: must be one of {', '.join(self.to_proto)}. Got: {member!r}")
        return number


_STATUS = EnumMapping(AllocationStatus, pb.AllocationStatus, "ALLOCATION_STATUS_")
_ACTION = EnumMapping(TrajectoryAction, pb.TrajectoryAction, "TRAJECTORY_ACTION_")
_TURN = EnumMapping(Turn, pb.Turn, "TURN_")
#: the library enums of the proto's enums (:class:`EnumMapping`); the controller mode is a
#: string on the wire (:class:`ControllerMode` checks it)
ENUMS = (_STATUS, _ACTION, _TURN)


# ---------------------------------------------------------------- writing helpers
# They build messages from values and may raise TypeError, ValueError, AttributeError
# or IndexError on a malformed value; to_message turns those into MessageError.


def _list(values) -> list:
    return np.asarray(values, dtype=float).tolist()


def _bool_list(values) -> list:
    return np.asarray(values, dtype=bool).tolist()


def _pose_message(pose) -> pb.Pose2D:
    x, y, psi = _list(pose)
    return pb.Pose2D(x=x, y=y, psi=psi)


def _twist_message(twist) -> pb.Twist2D:
    vx, vy, wz = _list(twist)
    return pb.Twist2D(vx=vx, vy=vy, wz=wz)


def _gains_message(gains: Gains) -> pb.Gains:
    return pb.Gains(kp=_list(gains.kp), kd=_list(gains.kd))


# ---------------------------------------------------------------- encoder frame, truth


def _encoder_frame_message(value: EncoderFrame) -> pb.EncoderFrame:
    flags = pb.DriverFlags(
        **{name: _bool_list(getattr(value.flags, name)) for name in DriverFlags._fields}
    )
    return pb.EncoderFrame(
        vehicle=value.vehicle,
        seq=value.seq,
        stamp=value.stamp,
        positions=_list(value.positions),
        rates=_list(value.rates),
        flags=flags,
    )


def _encoder_frame_value(message: pb.EncoderFrame) -> EncoderFrame:
    flags = _present(message, "flags")
    return EncoderFrame(
        _name("vehicle", message.vehicle),
        _present(message, "seq"),
        _stamp(message, "stamp"),
        _floats("positions", message.positions, 8),
        _floats("rates", message.rates, 8),
        DriverFlags(
            *(_bools(f"flags.{name}", getattr(flags, name), 8) for name in DriverFlags._fields)
        ),
    )


def _ground_truth_message(value: GroundTruth) -> pb.GroundTruth:
    contact_slip = np.asarray(value.contact_slip, dtype=float)
    if contact_slip.shape != (4, 2):
        raise ValueError(f"contact_slip: must have shape (4, 2). Got: {contact_slip.shape}")
    return pb.GroundTruth(
        vehicle=value.vehicle,
        seq=value.seq,
        stamp=value.stamp,
        pose_in_world=_pose_message(value.pose),
        twist_in_body=_twist_message(value.twist),
        contact_slip_longitudinal=contact_slip[:, 0].tolist(),
        contact_slip_lateral=contact_slip[:, 1].tolist(),
        mu=_list(value.mu),
    )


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
    return pb.TorqueCommand(
        vehicle=value.vehicle,
        frame_seq=value.frame_seq,
        frame_stamp=value.frame_stamp,
        torques=_list(value.torques),
        mode=value.mode,
        status=_STATUS.write("status", value.status),
        fallback_reason=value.fallback_reason,
    )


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


# ---------------------------------------------------------------- trajectory

# segment type -> its field of pcv.v1.Segment
_SEGMENT_KINDS = {
    Line: "line",
    Sine: "sine",
    Circle: "circle",
    Waypoints: "waypoints",
    Hold: "hold",
}


def _segment_message(segment) -> pb.Segment:
    kind = _SEGMENT_KINDS.get(type(segment))
    if kind is None:
        raise TypeError(f"segments: not a trajectory segment: {segment!r}")
    message = pb.Segment()
    body = getattr(message, kind)
    body.SetInParent()
    if kind == "waypoints":
        points = np.asarray(segment.points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(f"waypoints: points must have shape (n, 2). Got: {points.shape}")
        body.times.extend(_list(segment.times))
        body.x.extend(points[:, 0].tolist())
        body.y.extend(points[:, 1].tolist())
        return message
    for field in body.DESCRIPTOR.fields:  # the segment's attributes, by name
        if field.name == "turn":
            body.turn = _TURN.write("turn", segment.turn)
        else:
            setattr(body, field.name, getattr(segment, field.name))
    return message


def _segment_table(field: str, message: pb.Segment) -> dict:
    """A segment message as a config-file table (``[[trajectory.segments]]``)."""
    kind = message.WhichOneof("kind")
    if kind is None:
        raise _fail(field, f"no kind set; one of {', '.join(_SEGMENT_KINDS.values())}")
    body = getattr(message, kind)
    if kind == "waypoints":
        times, xs, ys = body.times, body.x, body.y
        if not len(times) == len(xs) == len(ys):
            raise _fail(
                f"{field}.waypoints",
                "times, x and y must have the same length. "
                f"Got: {len(times)}, {len(xs)}, {len(ys)}",
            )
        return {"kind": kind, "points": [list(point) for point in zip(times, xs, ys, strict=False)]}
    table = {"kind": kind}
    for descriptor in body.DESCRIPTOR.fields:
        name, value = descriptor.name, getattr(body, descriptor.name)
        if name == "turn":
            table["turn"] = _TURN.read(f"{field}.{kind}.turn", value)
        elif name == "direction":
            table["direction_deg"] = math.degrees(_number(f"{field}.{kind}.direction", value))
        else:
            table[name] = value
    return table


def _segments(message: pb.Trajectory) -> tuple:
    """The segments, checked by the config file's rules (allocator.control.trajectory)."""
    if not message.segments:
        raise _fail("segments", "missing; at least one segment")
    tables = [
        _segment_table(f"segments[{index}]", segment)
        for index, segment in enumerate(message.segments)
    ]
    try:
        segments = trajectory_from_table(Table({"segments": tables}, "", "")).segments
    except ConfigError as exc:  # "<path>: <key>: <reason>" -> "<key>: <reason>"
        raise MessageError(str(exc).removeprefix(f"{exc.path}: ")) from None
    except (ArithmeticError, ValueError) as exc:  # e.g. math.cos(inf) for extreme parameters
        raise _fail("segments", f"cannot be evaluated: {exc}") from None
    # the table carries degrees; keep the exact radians of the message
    return tuple(
        replace(segment, direction=getattr(part, part.WhichOneof("kind")).direction)
        if hasattr(segment, "direction")
        else segment
        for segment, part in zip(segments, message.segments, strict=False)
    )


def _trajectory_message(value: TrajectoryUpdate) -> pb.Trajectory:
    message = pb.Trajectory(
        action=_ACTION.write("action", value.action),
        segments=[_segment_message(segment) for segment in value.segments],
    )
    if value.start_pose is not None:
        message.start_pose_in_world.CopyFrom(_pose_message(value.start_pose))
    if value.start_stamp is not None:
        message.start_stamp = value.start_stamp
    return message


def _trajectory_value(message: pb.Trajectory) -> TrajectoryUpdate:
    action = _ACTION.read("action", message.action)
    segments = _segments(message)
    has_pose = message.HasField("start_pose_in_world")
    if action is TrajectoryAction.REPLACE and not has_pose:
        raise _fail("start_pose_in_world", "missing; required to replace")
    return TrajectoryUpdate(
        action,
        segments,
        _pose(message, "start_pose_in_world") if has_pose else None,
        _stamp(message, "start_stamp") if message.HasField("start_stamp") else None,
    )


# ---------------------------------------------------------------- allocator state


def _allocator_state_message(value: AllocatorState) -> pb.AllocatorState:
    message = pb.AllocatorState(
        vehicle=value.vehicle,
        frame_seq=value.frame_seq,
        frame_stamp=value.frame_stamp,
        mode=value.mode,
        solver=value.solver,
        estimated_pose_in_world=_pose_message(value.pose),
        estimated_twist_in_body=_twist_message(value.twist),
        slip=_list(value.slip),
        subset=_bool_list(value.subset),
        consensus=bool(value.consensus),
        pose_error_in_world=_pose_message(value.pose_error),
        status=_STATUS.write("status", value.status),
        fallback_reason=value.fallback_reason,
        iterations=value.iterations,
        solve_time=value.solve_time,
        residual=value.residual,
        timings=pb.PeriodTimings(**value.timings._asdict()),
    )
    if value.tracking_error is not None:
        message.tracking_error = value.tracking_error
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
            *(
                _number(f"timings.{name}", getattr(timings, name), low=0.0)
                for name in PeriodTimings._fields
            )
        ),
    )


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
    type: type
    to_message: Callable
    from_message: Callable


_CODECS = {
    MessageKind.ENCODER_FRAME: _Codec(
        pb.EncoderFrame, _encoder_frame_message, _encoder_frame_value
    ),
    MessageKind.GROUND_TRUTH: _Codec(pb.GroundTruth, _ground_truth_message, _ground_truth_value),
    MessageKind.TORQUE_COMMAND: _Codec(
        pb.TorqueCommand, _torque_command_message, _torque_command_value
    ),
    MessageKind.TRAJECTORY: _Codec(pb.Trajectory, _trajectory_message, _trajectory_value),
    MessageKind.ALLOCATOR_STATE: _Codec(
        pb.AllocatorState, _allocator_state_message, _allocator_state_value
    ),
    MessageKind.MODE_REQUEST: _Codec(pb.ModeRequest, _mode_request_message, _mode_request_value),
    MessageKind.MODE_REPLY: _Codec(pb.ModeReply, _mode_reply_message, _mode_reply_value),
}
#: the message kinds (:class:`MessageKind` members), in the order of the module docstring's table
KINDS = tuple(_CODECS)


def _codec(kind: MessageKind | str) -> _Codec:
    codec = _CODECS.get(kind) if isinstance(kind, str) else None
    if codec is None:
        raise MessageError(f"unknown message kind {kind!r}; one of {', '.join(KINDS)}")
    return codec


def from_message(kind: MessageKind | str, message: Message):
    """The library value of a parsed message, checked (module docstring).

    Raises:
        MessageError: ``"<kind>: <field>: <reason>"``.
    """
    codec = _codec(kind)
    if type(message) is not codec.type:
        raise MessageError(
            f"{kind}: expected a {codec.type.DESCRIPTOR.full_name}. Got: {type(message).__name__}"
        )
    version = message.schema_version
    if version not in SUPPORTED_VERSIONS:
        reason = (
            "missing (a payload cut short, or another message)"
            if version == 0
            else f"unsupported version {version}; this reader knows "
            f"{', '.join(map(str, SUPPORTED_VERSIONS))}"
        )
        raise MessageError(f"{kind}: schema_version: {reason}")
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


def to_message(kind: MessageKind | str, value) -> Message:
    """The message of a library value, checked by the reader's rules.

    Raises:
        MessageError: ``value`` is malformed or would not pass :func:`from_message`.
    """
    codec = _codec(kind)
    try:
        message = codec.to_message(value)
    except (TypeError, ValueError, AttributeError, IndexError) as exc:
        raise MessageError(f"{kind}: cannot encode {type(value).__name__}: {exc}") from None
    message.schema_version = SCHEMA_VERSION
    from_message(kind, message)
    return message


def encode(kind: MessageKind | str, value) -> bytes:
    """Serialize a library value (:func:`to_message`) to a payload."""
    return to_message(kind, value).SerializeToString()


def decode(kind: MessageKind | str, payload: bytes):
    """The checked library value of a payload.

    Raises:
        MessageError: and nothing else: unknown kind, not bytes, truncated or garbage
            bytes, wrong schema version, missing fields, wrong sizes, non-finite or
            out-of-range values.
    """
    codec = _codec(kind)
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError(f"{kind}: payload must be bytes. Got: {type(payload).__name__}")
    message = codec.type()
    try:
        message.ParseFromString(bytes(payload))
    except DecodeError as exc:
        raise MessageError(
            f"{kind}: truncated or not a {codec.type.DESCRIPTOR.full_name} ({exc})"
        ) from None
    return from_message(kind, message)
