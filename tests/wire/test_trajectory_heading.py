"""Heading profiles on the wire (pcv.v1.Segment.heading, issue 13 item 4): every kind
survives a round trip exactly, messages from before the field decode as before, and a
bad profile is a MessageError naming its field."""

import math

import numpy as np
import pytest

from allocator.control.heading import HeadingWaypoints, Tangent, YawRate
from allocator.control.trajectory import (
    Circle,
    Hold,
    Line,
    Sine,
    Trajectory,
    Waypoints,
    tangent_anchor,
)
from allocator.errors import MessageError, PcvError
from allocator.wire import TrajectoryUpdate, decode, encode
from allocator.wire.values import TrajectoryAction
from pcv_proto import pcv_pb2 as pb

#: a replace (start pose (0.5, 0, 0.25)) of a line, a right circle, waypoints and a hold,
#: encoded by the generated code of before the heading field (proto/pcv_pb2.py at 93d7278)
OLD_PAYLOAD = bytes.fromhex(
    "080112260a2409000000000000004011333333333333d33f19666666666666e63f21000000000000e03f"
    "121f1a1d090000000000000840119a9999999999c93f19000000000000f03f2802123822360a10000000"
    "0000000000000000000000f03f121000000000000000009a9999999999b93f1a10000000000000000000"
    "00000000000000120b2a0909000000000000f03f1a1209000000000000e03f19000000000000d03fa006"
    "01"
)

SINE = Sine(5.0, 0.2, 0.1, 2.0, 0.3, 1.0, Tangent(0.1))
SEGMENTS = [
    Line(3.0, 0.3, 0.7, 1.0, YawRate(0.61, 1.3)),
    Hold(2.0, HeadingWaypoints((0.0, 0.7, 2.0), (0.0, -0.3, 0.1))),
    Waypoints((0.0, 1.0, 2.0), ((0.0, 0.0), (0.1, 0.2), (0.3, 0.3)), YawRate(-0.2)),
    Circle(4.0, 0.4, 1.1, 0.3, False, 0.5),
    SINE,
    # the next tangent starts where the sine's ends: direction 0.9 + offset
    Circle(3.0, 0.4, 1.3, 0.9, True, 0.0, Tangent(SINE.travel_direction(5.0)[0] + 0.1 - 0.9)),
]
#: every kind of heading, from the start heading at which its tangents fit
HEADED = Trajectory(SEGMENTS, (0.1, -0.2, tangent_anchor(SEGMENTS)))


def test_every_heading_kind_survives_the_wire_exactly():
    trajectory = HEADED
    update = decode(
        "trajectory", encode("trajectory", TrajectoryUpdate.from_trajectory(trajectory))
    )
    assert update.segments == tuple(trajectory.segments)
    received = update.apply(None)
    for t in np.linspace(-1.0, trajectory.duration + 1.0, 301):
        for got, want in zip(
            received.reference(float(t)), trajectory.reference(float(t)), strict=True
        ):
            np.testing.assert_array_equal(got, want)
    assert any(received.reference(float(t)).velocity[2] != 0.0 for t in range(10))


def test_a_message_from_before_the_heading_field_decodes_as_before():
    update = decode("trajectory", OLD_PAYLOAD)
    assert update.action is TrajectoryAction.REPLACE
    assert update.segments == (
        Line(2.0, 0.3, 0.7, 0.5),
        Circle(3.0, 0.2, 1.0, 0.0, False, 0.0),
        Waypoints((0.0, 1.0), ((0.0, 0.0), (0.1, 0.0))),
        Hold(1.0),
    )
    assert all(segment.heading is None for segment in update.segments)
    trajectory = update.apply(None)
    for t in np.linspace(0.0, trajectory.duration + 1.0, 41):
        reference = trajectory.reference(float(t))
        assert reference.pose[2] == 0.25 and reference.velocity[2] == 0.0
        assert reference.acceleration[2] == 0.0
    # and a message without headings encodes to the same bytes as before the field
    assert encode("trajectory", update) == OLD_PAYLOAD


def _payload(heading: pb.HeadingProfile, segment: pb.Segment | None = None) -> bytes:
    message = pb.Trajectory(action=pb.TRAJECTORY_ACTION_REPLACE, schema_version=1)
    message.start_pose_in_world.SetInParent()
    part = message.segments.add()
    if segment is None:
        part.line.duration, part.line.speed = 3.0, 0.3
    else:
        part.CopyFrom(segment)
    part.heading.CopyFrom(heading)
    return message.SerializeToString()


@pytest.mark.parametrize(
    ("heading", "segment", "reason"),
    [
        (pb.HeadingProfile(), None, "segments[0].heading: no kind set"),
        (
            pb.HeadingProfile(rate=pb.YawRateHeading(rate=3.5)),
            None,
            "segments[0].heading.rate.rate: implies a peak yaw rate of 3.5 rad/s = 201 deg/s",
        ),
        (
            pb.HeadingProfile(rate=pb.YawRateHeading(rate=math.inf)),
            None,
            "segments[0].heading.rate.rate: must be finite",
        ),
        (
            pb.HeadingProfile(rate=pb.YawRateHeading(rate=1.0, ramp=9.0)),
            None,
            "segments[0].heading.rate.ramp: must be at most the segment's duration (3 s)",
        ),
        (
            pb.HeadingProfile(rate=pb.YawRateHeading(rate=2.0, ramp=0.1)),
            None,
            "segments[0].heading: implies a peak yaw acceleration of 30 rad/s^2",
        ),
        (
            pb.HeadingProfile(waypoints=pb.HeadingWaypoints(times=[0.0, 1.0], headings=[0.0])),
            None,
            "segments[0].heading.waypoints: times and headings must have the same length",
        ),
        (
            pb.HeadingProfile(waypoints=pb.HeadingWaypoints(times=[0.0, 9.0], headings=[0, 1])),
            None,
            "segments[0].heading.waypoints: the last time (9 s) must be at most",
        ),
        (
            pb.HeadingProfile(tangent=pb.TangentHeading(offset=0.0)),
            pb.Segment(hold=pb.HoldSegment(duration=1.0)),
            "segments[0].heading: a tangent heading needs a line, sine or circle segment",
        ),
    ],
)
def test_a_bad_heading_is_a_message_error_naming_its_field(heading, segment, reason):
    with pytest.raises(MessageError) as info:
        decode("trajectory", _payload(heading, segment))
    assert str(info.value) == f"trajectory: {reason}" or str(info.value).startswith(
        f"trajectory: {reason}"
    ), str(info.value)
    assert "\n" not in str(info.value)


def test_tangents_are_checked_among_the_message_and_against_the_trajectory_before():
    # two tangent circles that do not meet: rejected when decoded
    first = pb.Segment(
        circle=pb.CircleSegment(duration=2.0, speed=0.3, radius=1.0, turn=pb.TURN_LEFT)
    )
    second = pb.Segment(
        circle=pb.CircleSegment(duration=2.0, speed=0.3, radius=1.0, turn=pb.TURN_LEFT)
    )
    for part in (first, second):
        part.heading.tangent.SetInParent()
    message = pb.Trajectory(action=pb.TRAJECTORY_ACTION_APPEND, schema_version=1)
    message.segments.extend([first, second])  # the second starts at 0 rad, not 0.6
    with pytest.raises(
        MessageError, match=r"segments\[1\].heading: a tangent heading starts at 0 deg"
    ):
        decode("trajectory", message.SerializeToString())
    # one that fits on its own decodes; it is checked against the heading it follows
    message.segments.pop()
    update = decode("trajectory", message.SerializeToString())
    current = Trajectory([Line(1.0, 0.3, 0.0)], (0.0, 0.0, 0.0))
    assert update.apply(current).reference(1.5).pose[2] == pytest.approx(0.3 * 0.5)
    turned = Trajectory([Hold(1.0, YawRate(1.0))], (0.0, 0.0, 0.0))
    with pytest.raises(PcvError, match=r"segments\[1\].heading: .*segments\[0\]'s end"):
        update.apply(turned)
