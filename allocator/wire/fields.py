"""The field readers and writers every message conversion of :mod:`allocator.wire.codec`
uses, and the 1:1 mappings of the library's enums to the proto's. Each reader raises
:class:`~allocator.errors.MessageError` ``"<field>: <reason>"``; the codec prefixes the
kind. Names with an underscore are internal to :mod:`allocator.wire`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import StrEnum
from typing import Any, Generic, TypeVar, cast

import numpy as np
from google.protobuf.internal.enum_type_wrapper import EnumTypeWrapper
from google.protobuf.message import Message
from numpy.typing import ArrayLike, NDArray

from allocator.allocation.result import AllocationStatus
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.control.reference import Gains
from allocator.control.trajectory import (
    Turn,
)
from allocator.errors import MessageError, shown
from allocator.validation import NAME_PATTERN, as_float_list, as_number
from allocator.wire.values import (
    MAX_STAMP,
    TrajectoryAction,
)
from pcv_proto import pcv_pb2 as pb

# ---------------------------------------------------------------- reading helpers
# Each raises MessageError("<field>: <reason>"), or the InputError of a shared
# validator (allocator.validation), same text; from_message prefixes the kind.


def _fail(field: str, reason: str) -> MessageError:
    return MessageError(f"{field}: {reason}")


def _present(message: Message, field: str) -> Any:
    """The value of a field with presence (message or ``optional`` scalar)."""
    if not message.HasField(field):
        raise _fail(field, "missing")
    return getattr(message, field)


def _number(field: str, value: float, low: float | None = None, high: float | None = None) -> float:
    """A finite scalar field (:func:`allocator.validation.as_number`; its InputError
    becomes a MessageError in :func:`from_message`). A float within the bounds (every
    valid double field) passes on a fast path with the same verdict."""
    if (
        type(value) is float
        and math.isfinite(value)
        and (low is None or value >= low)
        and (high is None or value <= high)
    ):
        return value
    return as_number(field, value, low=low, high=high)


def _floats(
    field: str, values: Sequence[float], size: int, low: float | None = None
) -> NDArray[np.float64]:
    """A repeated double as a finite (size,) array, entries >= ``low`` if set
    (:func:`allocator.validation.as_float_list`); its length checked before it is copied."""
    return np.array(
        as_float_list(field, _sized(field, values, size)[:], size, low), dtype=np.float64
    )


def _bools(field: str, values: Sequence[bool], size: int) -> NDArray[np.bool_]:
    return np.array(_sized(field, values, size)[:], dtype=bool)


_Values = TypeVar("_Values", bound=Sequence[Any])


def _sized(field: str, values: _Values, size: int) -> _Values:
    """``values`` if it has ``size`` entries (a repeated field's length, known before
    its entries are copied)."""
    if len(values) != size:
        raise _fail(field, f"must have {size} values. Got: {len(values)}")
    return values


def _triple(message: Message, field: str, names: tuple[str, str, str]) -> NDArray[np.float64]:
    """A Pose2D or Twist2D field as a finite (3,) array."""
    value = _present(message, field)
    return np.array([_number(f"{field}.{name}", getattr(value, name)) for name in names])


def _pose(message: Message, field: str) -> NDArray[np.float64]:
    return _triple(message, field, ("x", "y", "psi"))


def _twist(message: Message, field: str) -> NDArray[np.float64]:
    return _triple(message, field, ("vx", "vy", "wz"))


def _stamp(message: Message, field: str) -> float:
    return _stamp_value(field, _present(message, field))


def _stamp_value(field: str, value: float) -> float:
    """A stamp [s]: finite, in [0, :data:`MAX_STAMP`]."""
    stamp = _number(field, value, low=0.0)
    if stamp > MAX_STAMP:  # the bound shown as 1e+10
        raise _fail(field, f"must be <= {MAX_STAMP:g}. Got: {shown(stamp)}")
    return stamp


def _name(field: str, value: str, choices: tuple[str, ...] | None = None) -> str:
    """A non-empty id: one of ``choices``, or matching :data:`NAME_PATTERN`."""
    if not value:
        raise _fail(field, "missing")
    if choices is not None and value not in choices:
        raise _fail(field, f"must be one of {', '.join(choices)}. Got: {shown(value)}")
    if choices is None and not NAME_PATTERN.fullmatch(value):
        raise _fail(field, f"must match {NAME_PATTERN.pattern}. Got: {shown(value)}")
    return value


def _optional_name(field: str, value: str, choices: tuple[str, ...] | None = None) -> str | None:
    return _name(field, value, choices) if value else None


def _mode(field: str, value: str) -> ControllerMode:
    return ControllerMode(_name(field, value, CONTROLLER_MODES))


def _optional_mode(field: str, value: str) -> ControllerMode | None:
    return _mode(field, value) if value else None


def _gains(message: Message, field: str) -> Gains:
    value = _present(message, field)
    return Gains(
        tuple(_floats(f"{field}.kp", value.kp, 3)), tuple(_floats(f"{field}.kd", value.kd, 3))
    )


_Member = TypeVar("_Member", bound=StrEnum)
_Number = TypeVar("_Number", bound=int)


class EnumMapping(Generic[_Member, _Number]):
    """A library :class:`~enum.StrEnum` and the protobuf enum it maps to 1:1: member
    ``NAME`` is proto value ``<prefix>NAME``; ``<prefix>UNSPECIFIED`` (0) has no member.

    Attributes:
        library: the StrEnum; proto: the protobuf enum's wrapper (``pcv_pb2.<Enum>``).
        to_proto: member -> proto number; from_proto: proto number -> member.

    Raises:
        ValueError: the two are not 1:1 (checked when the mapping is built).
    """

    def __init__(self, library: type[_Member], proto: EnumTypeWrapper, prefix: str) -> None:
        self.library, self.proto, self.prefix = library, proto, prefix
        names = {f"{prefix}{member.name}" for member in library}
        mapped = set(proto.keys()) - {f"{prefix}UNSPECIFIED"}
        if names != mapped:
            raise ValueError(
                f"{library.__name__} and {proto.DESCRIPTOR.full_name} differ: "
                f"{sorted(names ^ mapped)}"
            )
        # the proto's enum class (pcv_pb2.<Enum>, an int) is _Number; Value() is typed int
        self.to_proto: dict[_Member, _Number] = {
            member: cast(_Number, proto.Value(f"{prefix}{member.name}")) for member in library
        }
        self.from_proto = {number: member for member, number in self.to_proto.items()}

    def read(self, field: str, number: int) -> _Member:
        if number not in self.from_proto:
            shown = "missing" if number == 0 else f"unknown value {number}"
            raise _fail(field, f"{shown}; must be one of {', '.join(self.to_proto)}")
        return self.from_proto[number]

    def write(self, field: str, member: _Member | str) -> _Number:
        """The proto number of ``member`` (a member or its value)."""
        # a str looks a member up by value (StrEnum members hash and compare as their value)
        number = self.to_proto.get(cast(_Member, member)) if isinstance(member, str) else None
        if number is None:
            raise ValueError(
                f"{field}: must be one of {', '.join(self.to_proto)}. Got: {shown(member)}"
            )
        return number


_STATUS: EnumMapping[AllocationStatus, pb.AllocationStatus] = EnumMapping(
    AllocationStatus, pb.AllocationStatus, "ALLOCATION_STATUS_"
)
_ACTION: EnumMapping[TrajectoryAction, pb.TrajectoryAction] = EnumMapping(
    TrajectoryAction, pb.TrajectoryAction, "TRAJECTORY_ACTION_"
)
_TURN: EnumMapping[Turn, pb.Turn] = EnumMapping(Turn, pb.Turn, "TURN_")
#: the library enums of the proto's enums (:class:`EnumMapping`); the controller mode is a
#: string on the wire (:class:`ControllerMode` checks it)
ENUMS = (_STATUS, _ACTION, _TURN)


# ---------------------------------------------------------------- writing helpers
# They build messages from values and may raise TypeError, ValueError, AttributeError
# or IndexError on a malformed value; to_message turns those into MessageError.


def _list(values: ArrayLike) -> list[float]:
    floats: list[float] = np.asarray(values, dtype=float).tolist()
    return floats


def _bool_list(values: ArrayLike) -> list[bool]:
    bools: list[bool] = np.asarray(values, dtype=bool).tolist()
    return bools


def _pose_message(pose: ArrayLike) -> pb.Pose2D:
    x, y, psi = _list(pose)
    return pb.Pose2D(x=x, y=y, psi=psi)


# ---------------------------------------------------------------- checked writing helpers
# The writers of the per-period kinds check what they write by the reader's rules,
# on the very numbers that go into the message (protobuf stores doubles, bools and
# strings exactly), instead of re-reading the message: each raises the reader's
# MessageError or InputError, same text. tests/wire/test_messages.py holds that the
# verdicts are the reader's.


def _checked_floats(
    field: str, values: ArrayLike, size: int, low: float | None = None
) -> list[float]:
    """``values`` as a list for a repeated double, checked as :func:`_floats` reads it."""
    floats = _list(values)
    as_float_list(field, floats, size, low)
    return floats


def _checked_bools(field: str, values: ArrayLike, size: int) -> list[bool]:
    """``values`` as a list for a repeated bool, checked as :func:`_bools` reads it."""
    return _sized(field, _bool_list(values), size)


def _checked_pose(field: str, pose: ArrayLike) -> pb.Pose2D:
    """A Pose2D message, checked as :func:`_pose` reads it."""
    x, y, psi = _list(pose)
    return pb.Pose2D(
        x=_number(f"{field}.x", x), y=_number(f"{field}.y", y), psi=_number(f"{field}.psi", psi)
    )


def _checked_twist(field: str, twist: ArrayLike) -> pb.Twist2D:
    """A Twist2D message, checked as :func:`_twist` reads it."""
    vx, vy, wz = _list(twist)
    return pb.Twist2D(
        vx=_number(f"{field}.vx", vx), vy=_number(f"{field}.vy", vy), wz=_number(f"{field}.wz", wz)
    )


def _gains_message(gains: Gains) -> pb.Gains:
    return pb.Gains(kp=_list(gains.kp), kd=_list(gains.kd))
