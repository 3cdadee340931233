"""Trajectory messages: ``pcv.v1.Trajectory`` <-> :class:`~allocator.wire.values.TrajectoryUpdate`,
each segment read by the rules of a config file's ``[trajectory]`` table."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from allocator.config import Table
from allocator.control.heading import (
    MAX_HEADING_POINTS,
    Heading,
    HeadingWaypoints,
    Tangent,
    YawRate,
)
from allocator.control.trajectory import (
    MAX_SEGMENTS,
    MAX_WAYPOINTS,
    Circle,
    Hold,
    Line,
    Sine,
    Trajectory,
    Waypoints,
    segments_from_table,
    tangent_anchor,
)
from allocator.errors import ConfigError, InputError, MessageError, shown
from allocator.wire.fields import (
    _ACTION,
    _TURN,
    _fail,
    _list,
    _number,
    _pose,
    _pose_message,
    _stamp,
)
from allocator.wire.values import (
    TrajectoryAction,
    TrajectoryUpdate,
)
from pcv_proto import pcv_pb2 as pb

# ---------------------------------------------------------------- trajectory

# segment type -> its field of pcv.v1.Segment
_SEGMENT_KINDS = {
    Line: "line",
    Sine: "sine",
    Circle: "circle",
    Waypoints: "waypoints",
    Hold: "hold",
}


def _heading_message(heading: Heading, message: pb.HeadingProfile) -> None:
    if isinstance(heading, YawRate):
        message.rate.rate, message.rate.ramp = heading.rate, heading.ramp
    elif isinstance(heading, Tangent):
        message.tangent.offset = heading.offset
    elif isinstance(heading, HeadingWaypoints):
        message.waypoints.times.extend(_list(heading.times))
        message.waypoints.headings.extend(_list(heading.headings))
    else:
        raise TypeError(f"heading: not a heading profile: {shown(heading)}")


def _segment_message(segment: Any) -> pb.Segment:
    kind = _SEGMENT_KINDS.get(type(segment))
    if kind is None:
        raise TypeError(f"segments: not a trajectory segment: {shown(segment)}")
    message = pb.Segment()
    if segment.heading is not None:
        _heading_message(segment.heading, message.heading)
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


def _heading_table(field: str, message: pb.HeadingProfile) -> dict:
    """A heading profile message as a config-file table (a segment's ``heading``)."""
    kind = message.WhichOneof("kind")
    if kind is None:
        raise _fail(field, "no kind set; one of rate, waypoints, tangent")
    if kind == "rate":
        rate = _number(f"{field}.rate.rate", message.rate.rate)
        return {"kind": "rate", "rate_deg": math.degrees(rate), "ramp": message.rate.ramp}
    if kind == "tangent":
        offset = _number(f"{field}.tangent.offset", message.tangent.offset)
        return {"kind": "tangent", "offset_deg": math.degrees(offset)}
    times, headings = message.waypoints.times, message.waypoints.headings
    if max(len(times), len(headings)) > MAX_HEADING_POINTS:  # before anything is copied
        raise _fail(
            f"{field}.waypoints",
            f"at most {MAX_HEADING_POINTS} points. Got: {max(len(times), len(headings))}",
        )
    if len(times) != len(headings):
        raise _fail(
            f"{field}.waypoints",
            f"times and headings must have the same length. Got: {len(times)}, {len(headings)}",
        )
    return {
        "kind": "waypoints",
        "points": [[t, math.degrees(h)] for t, h in zip(times, headings, strict=True)],
    }


def _heading_value(message: pb.HeadingProfile) -> Heading:
    """The profile with the message's exact radians (the table carries degrees)."""
    kind = message.WhichOneof("kind")
    if kind == "rate":
        return YawRate(message.rate.rate, message.rate.ramp)
    if kind == "tangent":
        return Tangent(message.tangent.offset)
    return HeadingWaypoints(tuple(message.waypoints.times), tuple(message.waypoints.headings))


def _segment_table(field: str, message: pb.Segment) -> dict:
    """A segment message as a config-file table (``[[trajectory.segments]]``)."""
    kind = message.WhichOneof("kind")
    if kind is None:
        raise _fail(field, f"no kind set; one of {', '.join(_SEGMENT_KINDS.values())}")
    table: dict[str, Any] = (
        {"heading": _heading_table(f"{field}.heading", message.heading)}
        if message.HasField("heading")
        else {}
    )
    body = getattr(message, kind)
    if kind == "waypoints":
        times, xs, ys = body.times, body.x, body.y
        if max(len(times), len(xs), len(ys)) > MAX_WAYPOINTS:  # before anything is copied
            raise _fail(
                f"{field}.waypoints",
                f"at most {MAX_WAYPOINTS} points. Got: {max(len(times), len(xs), len(ys))}",
            )
        if not len(times) == len(xs) == len(ys):
            raise _fail(
                f"{field}.waypoints",
                "times, x and y must have the same length. "
                f"Got: {len(times)}, {len(xs)}, {len(ys)}",
            )
        points = [list(point) for point in zip(times, xs, ys, strict=False)]
        return {"kind": kind, "points": points, **table}
    table["kind"] = kind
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
    """The segments, checked by the config file's rules (allocator.control.trajectory);
    their tangent headings among themselves (from where the first one starts on its
    path), and against the heading before them when the update is applied."""
    if not message.segments:
        raise _fail("segments", "missing; at least one segment")
    if len(message.segments) > MAX_SEGMENTS:  # before any is read
        raise _fail("segments", f"at most {MAX_SEGMENTS}. Got: {len(message.segments)}")
    tables = [
        _segment_table(f"segments[{index}]", segment)
        for index, segment in enumerate(message.segments)
    ]
    try:
        segments = segments_from_table(Table({"segments": tables}, "", ""))
        Trajectory(segments, (0.0, 0.0, tangent_anchor(segments)))  # chained: 0 without a tangent
    except ConfigError as exc:  # "<path>: <key>: <reason>" -> "<key>: <reason>"
        raise MessageError(_wire_names(str(exc).removeprefix(f"{exc.path}: "))) from None
    except InputError as exc:  # a chain's own check: "segments[i].heading: <reason>"
        raise MessageError(str(exc)) from None
    except (ArithmeticError, ValueError) as exc:  # e.g. math.cos(inf) for extreme parameters
        raise _fail("segments", f"cannot be evaluated: {exc}") from None
    # the table carries degrees; keep the exact radians of the message
    return tuple(
        _exact(segment, part) for segment, part in zip(segments, message.segments, strict=False)
    )


#: a heading's key in a config file -> its field in the message (the file's degrees
#: are the message's radians, so the file's "(got <degrees>)" is left off)
_HEADING_FIELDS = {
    "heading.rate_deg": "heading.rate.rate",
    "heading.ramp": "heading.rate.ramp",
    "heading.offset_deg": "heading.tangent.offset",
    "heading.points": "heading.waypoints",
}


def _wire_names(text: str) -> str:
    """``segments[i].<key>: <reason>`` with a heading's file key as its message field."""
    key, _, reason = text.partition(": ")
    for file_key, wire_field in _HEADING_FIELDS.items():
        if key.endswith(f"].{file_key}"):
            return f"{key.removesuffix(file_key)}{wire_field}: {reason.split(' (got ')[0]}"
    return text


def _exact(segment: Any, part: pb.Segment) -> Any:
    """``segment`` with the exact direction and heading of its message ``part``."""
    changes: dict[str, Any] = {}
    if hasattr(segment, "direction"):
        changes["direction"] = getattr(part, part.WhichOneof("kind")).direction
    if part.HasField("heading"):
        changes["heading"] = _heading_value(part.heading)
    return replace(segment, **changes) if changes else segment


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
