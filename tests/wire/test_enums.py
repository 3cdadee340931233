"""The enums where the code branches (allocation status, controller mode, message kind,
trajectory action, turn, health counters): their serialized strings, their 1:1 mapping
to the proto's enums, and the plain names users pass still accepted."""

from __future__ import annotations

import json
import logging
import re
from enum import StrEnum

import numpy as np
import pytest

from allocator import Controller, wire
from allocator.allocation import MODES, STATUSES, Allocation, AllocationMode, AllocationStatus
from allocator.allocation.backends import SolveStatus
from allocator.cli.main import build_parser
from allocator.config import Table
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.control.trajectory import Circle, Turn, trajectory_from_table
from allocator.errors import UnknownModeError
from allocator.service.health import REJECTED_KINDS, CounterKey, CounterKind, Health, format_health
from allocator.wire import codec, fields
from allocator.wire.kinds import MessageKind
from allocator.wire.values import TRAJECTORY_ACTIONS, TrajectoryAction, TrajectoryUpdate
from pcv_proto import pcv_pb2 as pb
from tests.helpers import ROOT

# the strings in configs, CLI arguments, recordings and JSON: they must never change
SERIALIZED = {
    AllocationStatus: (
        "optimal",
        "ok",
        "saturated",
        "fallback_infeasible",
        "fallback_solver_error",
        "fallback_overrun",
    ),
    ControllerMode: ("naive", "pd", "pinv", "qp"),
    AllocationMode: ("pinv", "qp"),
    SolveStatus: ("optimal", "infeasible", "error"),
    MessageKind: (
        "encoder_frame",
        "ground_truth",
        "torque_command",
        "trajectory",
        "allocator_state",
        "allocator_states",
        "mode_request",
        "mode_reply",
    ),
    TrajectoryAction: ("replace", "append"),
    Turn: ("left", "right"),
    CounterKind: (
        "encoders",
        "trajectory",
        "mode",
        "torques",
        "state",
        "fallback",
        "deadline",
        "plant",
        "watchdog",
        "restart",
        "glitch",
        "gap",
        "internal",
    ),
}


@pytest.mark.parametrize("enum", SERIALIZED, ids=lambda enum: enum.__name__)
def test_each_enum_serializes_to_the_strings_of_before(enum):
    assert issubclass(enum, StrEnum)
    assert tuple(member.value for member in enum) == SERIALIZED[enum]
    for member in enum:
        assert str(member) == f"{member}" == member.value
        assert json.dumps(member) == json.dumps(member.value)
        assert json.dumps({member: 1}, indent=2) == json.dumps({member.value: 1}, indent=2)
        assert enum(member.value) is member  # a name read back is the member


def test_the_compatibility_tuples_hold_the_members_in_order():
    assert tuple(AllocationStatus) == STATUSES
    assert tuple(ControllerMode) == CONTROLLER_MODES
    assert tuple(AllocationMode) == MODES
    assert tuple(TrajectoryAction) == TRAJECTORY_ACTIONS
    assert tuple(MessageKind) == wire.KINDS
    assert "qp" in CONTROLLER_MODES and "bogus" not in CONTROLLER_MODES  # plain names work


def test_is_fallback_is_true_exactly_for_the_fallback_statuses():
    fallbacks = {status for status in AllocationStatus if status.is_fallback}
    assert fallbacks == {
        AllocationStatus.FALLBACK_INFEASIBLE,
        AllocationStatus.FALLBACK_SOLVER_ERROR,
        AllocationStatus.FALLBACK_OVERRUN,
    }
    for status in AllocationStatus:
        allocation = Allocation(np.zeros(8), AllocationMode.QP, "daqp", status, 0, 0.0, 0.0, 0.0)
        assert allocation.fallback is status.is_fallback
        # a status given by its name (e.g. read from a JSON file) says the same
        assert allocation._replace(status=status.value).fallback is status.is_fallback


# ---------------------------------------------------------------- proto mapping


def _proto_values(mapping: fields.EnumMapping) -> dict[str, int]:
    """The proto enum's names and numbers but *_UNSPECIFIED (which must be 0)."""
    values = dict(mapping.proto.items())
    assert values.pop(f"{mapping.prefix}UNSPECIFIED") == 0
    return values


@pytest.mark.parametrize("mapping", fields.ENUMS, ids=lambda m: m.library.__name__)
def test_the_mapping_to_the_proto_enum_is_total_both_ways(mapping):
    proto = _proto_values(mapping)
    # every member has exactly one proto value, and every proto value one member
    assert sorted(mapping.to_proto) == sorted(mapping.library)
    assert sorted(mapping.from_proto) == sorted(proto.values())
    assert len(set(mapping.to_proto.values())) == len(mapping.library)
    for member in mapping.library:
        number = mapping.to_proto[member]
        assert mapping.proto.Name(number) == f"{mapping.prefix}{member.name}"
        assert mapping.from_proto[number] is member
        assert mapping.read("field", number) is member
        assert mapping.write("field", member) == mapping.write("field", member.value) == number


def test_every_proto_enum_has_a_library_enum_and_the_mode_is_a_checked_string():
    mapped = {mapping.proto.DESCRIPTOR.name for mapping in fields.ENUMS}
    assert (
        mapped
        == set(pb.DESCRIPTOR.enum_types_by_name)
        == {"AllocationStatus", "TrajectoryAction", "Turn"}
    )
    libraries = {mapping.library for mapping in fields.ENUMS}
    assert libraries == {AllocationStatus, TrajectoryAction, Turn}
    # no ControllerMode in the proto: `mode` is a string, named as ControllerMode's values
    for message in (pb.TorqueCommand, pb.AllocatorState, pb.ModeRequest, pb.ModeReply):
        field = message.DESCRIPTOR.fields_by_name["mode"]
        assert field.type == field.TYPE_STRING
    proto = (ROOT / "pcv_proto/pcv.proto").read_text()
    comments = re.findall(r"mode = \d+;.*?((?:\w+ \| )+\w+)", proto)
    assert len(comments) == 3 and set(comments) == {" | ".join(ControllerMode)}


def test_a_mapping_that_is_not_total_is_refused_when_built():
    class Partial(StrEnum):
        OPTIMAL = "optimal"

    class Extra(StrEnum):
        LEFT = "left"
        RIGHT = "right"
        STRAIGHT = "straight"

    with pytest.raises(ValueError, match="ALLOCATION_STATUS_OK"):
        fields.EnumMapping(Partial, pb.AllocationStatus, "ALLOCATION_STATUS_")
    with pytest.raises(ValueError, match="TURN_STRAIGHT"):
        fields.EnumMapping(Extra, pb.Turn, "TURN_")


def test_every_message_kind_has_the_codec_of_its_proto_message():
    for kind in MessageKind:
        name = "".join(part.capitalize() for part in kind.value.split("_"))
        assert codec._CODECS[kind].type.DESCRIPTOR.full_name == f"pcv.v1.{name}"


def test_decoded_values_carry_members_and_names_are_accepted_on_encode(vehicle):
    controller = Controller(vehicle, "pinv")
    period = controller.step(np.zeros(8), np.zeros(8), 1e-3, controller_reference())
    command = wire.TorqueCommand.from_period("pcv-1", 3, 3e-3, "pinv", period)
    assert command.mode is ControllerMode.PINV
    decoded = wire.decode("torque_command", wire.encode(MessageKind.TORQUE_COMMAND, command))
    assert decoded.mode is ControllerMode.PINV
    assert type(decoded.status) is AllocationStatus and decoded.status == period.allocation.status
    # a value built with plain names encodes to the same bytes as one built with members
    by_name = command._replace(mode="pinv", status=command.status.value)
    assert wire.encode("torque_command", by_name) == wire.encode(
        MessageKind.TORQUE_COMMAND, command
    )
    payload = wire.encode("mode_request", wire.ModeRequest("qp"))
    request = wire.decode(MessageKind.MODE_REQUEST, payload)
    assert request.mode is ControllerMode.QP


def test_a_trajectory_action_and_a_turn_survive_the_wire_as_members():
    trajectory = trajectory_from_table(
        Table(
            {
                "start_pose": [0.0, 0.0, 0.0],
                "segments": [
                    {
                        "kind": "circle",
                        "duration": 2.0,
                        "speed": 0.2,
                        "radius": 1.0,
                        "turn": "right",
                    }
                ],
            },
            "test",
            "",
        )
    )
    circle = trajectory.segments[0]
    assert isinstance(circle, Circle) and circle.left is False and circle.turn is Turn.RIGHT
    update = TrajectoryUpdate.from_trajectory(trajectory)
    assert update.action is TrajectoryAction.REPLACE
    decoded = wire.decode("trajectory", wire.encode(MessageKind.TRAJECTORY, update))
    assert decoded.action is TrajectoryAction.REPLACE
    assert decoded.segments[0].turn is Turn.RIGHT
    appended = TrajectoryUpdate("append", (Circle(1.0, 0.1, 1.0),))  # a plain name works
    assert appended.apply(trajectory).segments[-1].turn is Turn.LEFT
    assert wire.decode("trajectory", wire.encode("trajectory", appended)).action is (
        TrajectoryAction.APPEND
    )


def controller_reference():
    from allocator.control.reference import Reference

    return Reference(np.zeros(3), np.array([0.1, 0.0, 0.0]), np.zeros(3))


# ---------------------------------------------------------------- controller mode


def test_a_controller_takes_a_mode_by_name_or_member(vehicle):
    for mode in ControllerMode:
        by_name, by_member = Controller(vehicle, mode.value), Controller(vehicle, mode)
        assert by_name.mode is by_member.mode is mode
        expected = AllocationMode.QP if mode is ControllerMode.QP else AllocationMode.PINV
        assert by_name.allocator.mode is expected
    controller = Controller(vehicle, mode="qp")
    controller.switch("naive")
    assert controller.mode is ControllerMode.NAIVE


@pytest.mark.parametrize("bad", ["bogus", "QP", "", None, 3])
def test_an_unknown_mode_is_refused_with_the_same_message(vehicle, bad):
    with pytest.raises(UnknownModeError) as raised:
        Controller(vehicle, mode=bad)
    assert str(raised.value) == (
        f"mode: unknown controller mode {bad!r}; choose one of naive, pd, pinv, qp"
    )


def test_the_cli_lists_and_parses_the_plain_mode_names(capsys):
    parser = build_parser()
    with pytest.raises(SystemExit):  # the service: the product's modes
        parser.parse_args(["serve", "configs/paper.toml", "--mode", "bogus"])
    error = capsys.readouterr().err
    assert "(choose from 'naive', 'pd', 'pinv', 'qp')" in error and "ControllerMode" not in error
    with pytest.raises(SystemExit):  # a simulation also takes the oracle bound
        parser.parse_args(["run", "configs/paper.toml", "--mode", "bogus"])
    error = capsys.readouterr().err
    assert "(choose from 'naive', 'pd', 'pinv', 'qp', 'oracle')" in error
    assert "ControllerMode" not in error
    assert parser.parse_args(["run", "configs/paper.toml", "--mode", "pd"]).mode == "pd"


# ---------------------------------------------------------------- health counters


def test_health_counters_are_structured_and_reported_by_name():
    health = Health("allocator", "pcv-1", logging.getLogger("test"))
    assert health.count(CounterKind.ENCODERS, "stale seq", "seq 3") == 1
    assert health.count("encoders", "stale seq", "seq 2") == 2  # a kind by name
    health.count(CounterKind.FALLBACK, AllocationStatus.FALLBACK_INFEASIBLE, "infeasible")
    health.count(CounterKind.RESTART, "plant restarted", "token", logging.INFO)
    health.count(CounterKind.MODE, "request refused", "no such solver")
    key = CounterKey(CounterKind.ENCODERS, "stale seq")
    assert health.counts[key] == 2 and key.name == "encoders: stale seq"
    assert all(type(key.kind) is CounterKind for key in health.counts)
    assert health.rejected() == {"encoders: stale seq": 2, "mode: request refused": 1}
    report = json.loads(json.dumps(health.report(answered=5, mode=ControllerMode.QP)))
    assert list(report) == [
        "version",
        "node",
        "vehicle",
        "uptime_s",
        "counts",
        "rejected_total",
        "answered",
        "mode",
    ]
    assert report["counts"] == {
        "encoders: stale seq": 2,
        "fallback: fallback_infeasible": 1,
        "mode: request refused": 1,
        "restart: plant restarted": 1,
    }
    assert report["rejected_total"] == 3 and report["mode"] == "qp"
    text = format_health(report)
    assert "mode qp," in text and "  fallback: fallback_infeasible: 1" in text
    assert health.summary() == (
        "encoders: stale seq: 2, fallback: fallback_infeasible: 1, "
        "mode: request refused: 1, restart: plant restarted: 1"
    )


def test_the_rejected_kinds_are_the_inputs_of_the_two_nodes():
    assert (
        {kind for kind in CounterKind if kind.is_rejected_input}
        == REJECTED_KINDS
        == {
            CounterKind.ENCODERS,
            CounterKind.TRAJECTORY,
            CounterKind.MODE,
            CounterKind.TORQUES,
            CounterKind.STATE,
        }
    )
    keys = wire.vehicle_keys("pcv-1")
    for kind in REJECTED_KINDS:  # named after the key the input arrives on
        assert getattr(keys, kind.value) == f"pcv/pcv-1/{kind}"


def test_an_unknown_counter_kind_is_refused():
    health = Health("plant", "pcv-1", logging.getLogger("test"))
    with pytest.raises(ValueError):
        health.count("encoder", "stale seq")
    assert not health.counts
