"""The wire contract (pcv_proto/pcv.proto) and its codec (allocator.wire.codec): generated
code in sync and on a matching runtime, round trips of every message, and a decoder
that answers truncated, garbage, wrong-version, wrong-size and non-finite payloads
with a MessageError naming the reason."""

import importlib.metadata
import math
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from google.protobuf import __version__ as PROTOBUF_VERSION
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator import Controller, Gains, wire
from allocator.allocation import STATUSES, AllocationStatus
from allocator.config import read_toml
from allocator.control.modes import ControllerMode
from allocator.control.trajectory import Circle, Hold, Line, Sine, Waypoints, trajectory_from_table
from allocator.errors import InputError, MessageError, PcvError
from allocator.wire import (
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
    decode,
    encode,
    from_message,
    to_message,
)
from allocator.wire.values import TrajectoryAction
from pcv_proto import pcv_pb2 as pb
from tests.helpers import ROOT, protoc

GENERATED = ("pcv_pb2.py", "pcv_pb2.pyi")
VERSION_LAST = b"\xa0\x06\x01"  # field 100, varint, value 1: every payload's last bytes
GUARD = "could not read the message"  # from_message's reason for a reader bug


# ---------------------------------------------------------------- generated code


def _grpcio_tools_version() -> str:
    try:
        return importlib.metadata.version("grpcio-tools")
    except importlib.metadata.PackageNotFoundError:
        pytest.fail(
            "grpcio-tools is not installed; it generates pcv_proto/pcv_pb2.py and is in the "
            "'test' extra: python3 -m pip install -e '.[test]'"
        )


def test_generated_code_is_what_the_pinned_protoc_makes_of_the_proto(tmp_path):
    tools = _grpcio_tools_version()
    fresh_folder = protoc("pcv_proto/pcv.proto", tmp_path)
    for name in GENERATED:
        fresh, committed = (
            (fresh_folder / name).read_text(),
            (ROOT / "pcv_proto" / name).read_text(),
        )
        assert fresh == committed, (
            f"pcv_proto/{name} differs from what grpcio-tools {tools} generates from "
            f"pcv_proto/pcv.proto: "
            f"regenerate it with the proto header's command, with the grpcio-tools of the "
            f"'test' extra"
        )


def _gencode_version() -> tuple[int, ...]:
    text = (ROOT / "pcv_proto" / "pcv_pb2.py").read_text()
    return tuple(
        map(int, re.search(r"Protobuf Python Version: (\d+)\.(\d+)\.(\d+)", text).groups())
    )


def test_installed_protobuf_runtime_accepts_the_generated_code():
    gencode = _gencode_version()
    runtime = tuple(map(int, PROTOBUF_VERSION.split(".")[:3]))
    assert runtime[0] == gencode[0] and runtime >= gencode, (PROTOBUF_VERSION, gencode)


def test_pyproject_pins_the_runtime_and_the_generator_to_the_generated_code():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    major, minor, patch = _gencode_version()
    assert f"protobuf>={major}.{minor}.{patch},<{major + 1}" in project["dependencies"]
    tools = _grpcio_tools_version()
    assert f"grpcio-tools=={tools}" in project["optional-dependencies"]["test"], (
        f"the 'test' extra must pin the grpcio-tools that generated pcv_proto/pcv_pb2.py ({tools})"
    )


def test_every_repeated_number_is_packed_and_every_top_level_message_ends_with_its_version():
    for message in pb.DESCRIPTOR.message_types_by_name.values():
        for field in message.fields:
            if field.is_repeated and field.type != field.TYPE_MESSAGE:
                assert field.is_packed, f"{message.name}.{field.name}"
        if "schema_version" in message.fields_by_name:
            numbers = [field.number for field in message.fields]
            assert message.fields_by_name["schema_version"].number == 100 == max(numbers)


def test_every_field_has_a_comment_and_a_row_in_the_contract_doc():
    proto = (ROOT / "pcv_proto" / "pcv.proto").read_text()
    for line in proto.splitlines():
        if re.match(r"\s+(optional |repeated )?[\w.]+ \w+ = \d+;", line):
            assert "//" in line, line
    doc = (ROOT / "docs" / "messages.md").read_text()
    sections = dict(
        re.findall(r"^### `(\w+)`\n(.*?)(?=^##)", doc + "\n##", re.MULTILINE | re.DOTALL)
    )
    for message in pb.DESCRIPTOR.message_types_by_name.values():
        assert message.name in sections, f"docs/messages.md: no section for {message.name}"
        for field in message.fields:
            assert f"| `{field.name}` |" in sections[message.name], f"{message.name}.{field.name}"


def test_the_codec_imports_neither_zenoh_nor_sim():
    code = (
        "import sys, allocator.wire.codec; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'sim')))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert run.stdout.strip() == "[]"


def test_allocation_statuses_and_enum_values_match_one_to_one():
    names = {
        name.removeprefix("ALLOCATION_STATUS_").lower()
        for name in pb.AllocationStatus.DESCRIPTOR.values_by_name
    } - {"unspecified"}
    assert names == set(STATUSES)


# ---------------------------------------------------------------- sample values


def _sample_values() -> dict[str, object]:
    rng = np.random.default_rng(7)

    def bools(n=8):
        return rng.random(n) < 0.5

    segments = (
        Line(2.0, 0.3, -0.4, 0.5),
        Sine(10.0, 0.2, 0.5, 5.0, 1.2, 2.0),
        Circle(4.0, 0.25, 1.5, 0.3, True, 1.0),
        Circle(3.0, 0.1, 0.8, -2.0, False, 0.0),
        Waypoints((0.0, 1.0, 2.5, 4.0), ((0.0, 0.0), (0.5, 0.1), (0.9, 0.6), (1.0, 1.2))),
        Hold(1.5),
    )
    timings = PeriodTimings(85e-6, 140e-6, 1.02e-3)
    state = AllocatorState(
        "pcv-1",
        4321,
        4.321,
        ControllerMode.QP,
        "daqp",
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=8),
        bools(),
        True,
        rng.normal(size=3) * 0.01,
        0.0123,
        AllocationStatus.OPTIMAL,
        "",
        7,
        42e-6,
        1.5e-9,
        timings,
        np.array([0.8, 0.05, 0.3, 0.12]),
    )
    without_truth = state._replace(
        tracking_error=None,
        mode=ControllerMode.PINV,
        status=AllocationStatus.SATURATED,
        iterations=0,
        mu_estimate=None,
    )
    return {
        "encoder_frame": EncoderFrame(
            "pcv-1",
            17,
            0.017,
            rng.normal(size=8),
            rng.normal(size=8),
            DriverFlags(bools(), bools(), bools()),
        ),
        "encoder_frame_at_reset": EncoderFrame(
            "pcv-1", 0, 0.0, np.zeros(8), np.zeros(8), DriverFlags(*[np.zeros(8, bool)] * 3)
        ),
        "ground_truth": GroundTruth(
            "pcv-1",
            17,
            0.017,
            rng.normal(size=3),
            rng.normal(size=3),
            rng.normal(size=(4, 2)) * 1e-3,
            np.array([0.01, 0.8, 0.8, 0.4]),
        ),
        "torque_command": TorqueCommand(
            "pcv-1",
            17,
            0.017,
            rng.normal(size=8),
            ControllerMode.QP,
            AllocationStatus.FALLBACK_OVERRUN,
            "solve exceeded 300 us",
        ),
        "trajectory": TrajectoryUpdate(
            TrajectoryAction.REPLACE, segments, np.array([1.0, -2.0, 0.3]), 0.0
        ),
        "trajectory_append": TrajectoryUpdate(TrajectoryAction.APPEND, segments[:2]),
        "allocator_state": state,
        "allocator_state_without_truth": without_truth,
        "allocator_states": AllocatorStates(
            (state, without_truth._replace(frame_seq=4322, frame_stamp=4.322))
        ),
        "allocator_states_of_one": AllocatorStates((state,)),
        "mode_request": ModeRequest(
            ControllerMode.PINV, "osqp", Gains((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
        ),
        "mode_request_query": ModeRequest(),
        "mode_reply": ModeReply(
            False, "solver: not installed: 'gurobi'", ControllerMode.QP, "daqp", Gains()
        ),
    }


SAMPLES = _sample_values()


def _kind(sample: str) -> str:
    """The kind of a sample's name: the longest kind it starts with."""
    return max((kind for kind in wire.KINDS if sample.startswith(kind)), key=len)


def assert_same(actual, expected, where="value"):
    """Equal values, arrays compared exactly with their dtype kind, recursing into tuples."""
    if isinstance(expected, np.ndarray) or isinstance(actual, np.ndarray):
        assert isinstance(actual, np.ndarray), where
        expected = np.asarray(expected)
        assert actual.dtype.kind == expected.dtype.kind, where
        np.testing.assert_array_equal(actual, expected, err_msg=where)
    elif isinstance(expected, tuple) and hasattr(expected, "_fields"):
        assert type(actual) is type(expected), where
        for name in expected._fields:
            assert_same(getattr(actual, name), getattr(expected, name), f"{where}.{name}")
    elif isinstance(expected, tuple) and expected and all(hasattr(e, "_fields") for e in expected):
        assert type(actual) is tuple and len(actual) == len(expected), where  # e.g. states
        for i, (a, e) in enumerate(zip(actual, expected, strict=True)):
            assert_same(a, e, f"{where}[{i}]")
    else:
        assert actual == expected, where
        assert type(actual) is type(expected) or isinstance(expected, float), where


@pytest.mark.parametrize("sample", SAMPLES)
def test_round_trip_gives_equal_values_and_the_same_bytes(sample):
    kind, value = _kind(sample), SAMPLES[sample]
    payload = encode(kind, value)
    decoded = decode(kind, payload)
    assert_same(decoded, value)
    assert encode(kind, decoded) == payload
    assert_same(from_message(kind, to_message(kind, value)), value)
    assert payload.endswith(VERSION_LAST)


def test_packed_encoding_costs_two_bytes_per_array():
    frame = SAMPLES["encoder_frame"]
    message = to_message("encoder_frame", frame)
    for name in ("positions", "rates"):
        alone = type(message)()
        getattr(alone, name).extend(getattr(message, name))
        assert alone.ByteSize() == 2 + 8 * 8


def test_decode_accepts_bytearray_and_memoryview():
    payload = encode("encoder_frame", SAMPLES["encoder_frame"])
    for view in (bytearray(payload), memoryview(payload)):
        assert_same(decode("encoder_frame", view), SAMPLES["encoder_frame"])


def test_trajectory_from_the_paper_config_survives_the_wire():
    trajectory = trajectory_from_table(
        read_toml(ROOT / "configs" / "paper.toml").table("trajectory")
    )
    update = decode(
        "trajectory", encode("trajectory", TrajectoryUpdate.from_trajectory(trajectory))
    )
    received = update.apply(None)
    for t in np.linspace(-1.0, trajectory.duration + 1.0, 97):
        for got, want in zip(received.reference(t), trajectory.reference(t), strict=False):
            np.testing.assert_array_equal(got, want)


def test_append_chains_after_the_current_trajectory_and_needs_one():
    first = SAMPLES["trajectory"].apply(None)
    append = SAMPLES["trajectory_append"]
    chained = append.apply(first)
    assert chained.duration == pytest.approx(first.duration + 12.0)
    np.testing.assert_array_equal(chained.start_pose, first.start_pose)
    np.testing.assert_allclose(
        chained.reference(first.duration).pose, first.reference(first.duration + 1.0).pose
    )
    with pytest.raises(InputError, match="replace first"):
        append.apply(None)


def test_values_of_a_controller_period_survive_the_wire(vehicle):
    trajectory = SAMPLES["trajectory"].apply(None)
    controller = Controller(vehicle, "qp", pose=trajectory.start_pose)
    q = np.zeros(8)
    q[1::2] = [0.1, -0.2, 0.3, 0.0]
    period = controller.step(q, np.full(8, 0.05), 1e-3, trajectory.reference(1e-3))
    command = TorqueCommand.from_period("pcv-1", 1, 1e-3, "qp", period)
    state = AllocatorState.from_period(
        "pcv-1",
        1,
        1e-3,
        "qp",
        "daqp",
        period,
        PeriodTimings(1e-4, 2e-4, 1e-3),
        tracking_error=0.002,
    )
    assert_same(decode("torque_command", encode("torque_command", command)), command)
    assert_same(decode("allocator_state", encode("allocator_state", state)), state)
    assert command.status == state.status == period.allocation.status


@pytest.mark.dart
def test_frames_and_truth_of_the_dart_plant_survive_the_wire(vehicle):
    from pcv_sim.dart_plant import DartPlant
    from pcv_sim.plant import PlantConfig

    with DartPlant(
        vehicle, PlantConfig(physics_dt=1e-3, control_period=2e-3, settle_time=0.05)
    ) as plant:
        plant.reset(seed=3)
        torque = np.tile([20.0, 0.5], 4)
        for _ in range(20):
            frame = plant.step(torque)
        truth = plant.truth()
    sent = EncoderFrame("pcv-1", frame.seq, frame.stamp, frame.positions, frame.rates, frame.flags)
    received = decode("encoder_frame", encode("encoder_frame", sent))
    assert (received.seq, received.stamp) == (20, frame.stamp)
    for name in ("positions", "rates"):
        np.testing.assert_array_equal(getattr(received, name), getattr(frame, name))
    for name in DriverFlags._fields:
        np.testing.assert_array_equal(getattr(received.flags, name), getattr(frame.flags, name))
    sent = GroundTruth(
        "pcv-1", frame.seq, truth.stamp, truth.pose, truth.twist, truth.contact_slip, truth.mu
    )
    assert_same(decode("ground_truth", encode("ground_truth", sent)), sent)


# ---------------------------------------------------------------- malformed payloads


def assert_rejected(kind: str, payload: bytes, *reasons: str) -> str:
    """decode raises MessageError, not the reader-bug guard, with one of ``reasons``."""
    with pytest.raises(MessageError) as caught:
        decode(kind, payload)
    text = str(caught.value)
    assert text.startswith(f"{kind}: ") and GUARD not in text, text
    assert not reasons or any(reason in text for reason in reasons), text
    return text


@pytest.mark.parametrize("sample", SAMPLES)
def test_every_truncation_is_rejected(sample):
    kind = _kind(sample)
    payload = encode(kind, SAMPLES[sample])
    for size in range(len(payload)):
        assert_rejected(kind, payload[:size], "truncated", "schema_version: missing")


@pytest.mark.parametrize("kind", wire.KINDS)
def test_random_bytes_are_rejected(kind):
    rng = np.random.default_rng(sum(map(ord, kind)))
    for _ in range(300):
        payload = rng.integers(0, 256, size=int(rng.integers(0, 200)), dtype=np.uint8).tobytes()
        assert_rejected(kind, payload)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # numpy on values near 1e308
@pytest.mark.parametrize("sample", SAMPLES)
def test_corrupted_bytes_decode_or_are_rejected_never_crash(sample):
    kind = _kind(sample)
    payload = bytearray(encode(kind, SAMPLES[sample]))
    rng = np.random.default_rng(len(payload))
    for _ in range(200):
        corrupted = payload.copy()
        for index in rng.integers(0, len(payload), size=int(rng.integers(1, 4))):
            corrupted[index] = int(rng.integers(0, 256))
        try:
            decode(kind, bytes(corrupted))
        except MessageError as exc:
            assert GUARD not in str(exc), str(exc)


def test_a_payload_of_another_kind_is_rejected():
    for sample, value in SAMPLES.items():
        payload = encode(_kind(sample), value)
        for kind in wire.KINDS:
            if kind != _kind(sample) and (kind, _kind(sample)) != ("mode_request", "mode_reply"):
                assert_rejected(kind, payload)


@pytest.mark.parametrize(
    "version, reason",
    [
        (2, "schema_version: unsupported version 2; this reader knows 1"),
        (0, "schema_version: missing"),
    ],
)
@pytest.mark.parametrize("sample", ["encoder_frame", "trajectory", "mode_request_query"])
def test_wrong_schema_version_is_rejected(sample, version, reason):
    kind = _kind(sample)
    message = to_message(kind, SAMPLES[sample])
    message.schema_version = version
    assert_rejected(kind, message.SerializeToString(), reason)


def _set(name, value):
    def edit(message):
        target = message
        *path, last = name.split(".")
        for part in path:
            target = getattr(target, part)
        setattr(target, last, value)

    return edit


def _pop(name):
    return lambda message: getattr(message, name).pop()


def _put(name, value, index=0):
    def edit(message):
        getattr(message, name)[index] = value

    return edit


def _append(name, value):
    return lambda message: getattr(message, name).append(value)


def _clear(name):
    return lambda message: message.ClearField(name)


def _segment(index, edit):
    return lambda message: edit(message.segments[index])


BAD = [  # sample, edit of its message, the reason that the error must give
    ("encoder_frame", _pop("positions"), "encoder_frame: positions: must have 8 values. Got: 7"),
    ("encoder_frame", _append("rates", 0.0), "encoder_frame: rates: must have 8 values. Got: 9"),
    ("encoder_frame", _clear("rates"), "encoder_frame: rates: must have 8 values. Got: 0"),
    ("encoder_frame", _put("positions", math.nan, 3), "encoder_frame: positions: must be finite"),
    ("encoder_frame", _put("rates", -math.inf), "encoder_frame: rates: must be finite"),
    ("encoder_frame", lambda m: m.flags.saturated.pop(), "flags.saturated: must have 8 values"),
    ("encoder_frame", _clear("flags"), "encoder_frame: flags: missing"),
    ("encoder_frame", _clear("seq"), "encoder_frame: seq: missing"),
    ("encoder_frame", _clear("stamp"), "encoder_frame: stamp: missing"),
    ("encoder_frame", _set("stamp", math.nan), "encoder_frame: stamp: must be finite"),
    ("encoder_frame", _set("stamp", -1e-3), "encoder_frame: stamp: must be >= 0.0"),
    ("encoder_frame", _set("stamp", 1e12), "encoder_frame: stamp: must be <= 1e+10"),
    ("encoder_frame", _set("vehicle", ""), "encoder_frame: vehicle: missing"),
    ("encoder_frame", _set("vehicle", "pcv/*"), "encoder_frame: vehicle: must match"),
    ("ground_truth", _clear("pose_in_world"), "ground_truth: pose_in_world: missing"),
    ("ground_truth", _set("pose_in_world.psi", math.inf), "pose_in_world.psi: must be finite"),
    ("ground_truth", _set("twist_in_body.vx", math.nan), "twist_in_body.vx: must be finite"),
    ("ground_truth", _pop("contact_slip_lateral"), "contact_slip_lateral: must have 4 values"),
    ("ground_truth", _append("mu", 0.5), "ground_truth: mu: must have 4 values. Got: 5"),
    ("ground_truth", _put("mu", -0.1), "ground_truth: mu: must be >= 0.0"),
    ("torque_command", _pop("torques"), "torque_command: torques: must have 8 values. Got: 7"),
    ("torque_command", _put("torques", math.nan), "torque_command: torques: must be finite"),
    ("torque_command", _clear("frame_seq"), "torque_command: frame_seq: missing"),
    ("torque_command", _set("status", 0), "torque_command: status: missing; must be one of"),
    ("torque_command", _set("status", 42), "torque_command: status: unknown value 42"),
    ("torque_command", _set("mode", "turbo"), "torque_command: mode: must be one of naive, pd"),
    (
        "trajectory",
        _set("action", 0),
        "trajectory: action: missing; must be one of replace, append",
    ),
    ("trajectory", _clear("segments"), "trajectory: segments: missing"),
    ("trajectory", _clear("start_pose_in_world"), "trajectory: start_pose_in_world: missing"),
    ("trajectory", _set("start_stamp", -1.0), "trajectory: start_stamp: must be >= 0.0"),
    ("trajectory", lambda m: m.segments.add(), "trajectory: segments[6]: no kind set"),
    ("trajectory", _segment(0, _set("line.speed", 2.5)), "segments[0].speed: must be <= 2.0"),
    ("trajectory", _segment(0, _set("line.duration", 0.0)), "segments[0].duration: must be > 0.0"),
    (
        "trajectory",
        _segment(0, _set("line.direction", math.nan)),
        "segments[0].line.direction: must be finite",
    ),
    (
        "trajectory",
        _segment(1, _set("sine.wavelength", -1.0)),
        "segments[1].wavelength: must be >= 0.01",
    ),
    ("trajectory", _segment(1, _set("sine.ramp", 99.0)), "segments[1].ramp: must be <= 10.0"),
    (
        "trajectory",
        _segment(1, _set("sine.amplitude", math.inf)),
        "segments[1].amplitude: must be finite",
    ),
    ("trajectory", _segment(2, _set("circle.turn", 0)), "segments[2].circle.turn: missing"),
    ("trajectory", _segment(2, _set("circle.radius", 0.0)), "segments[2].radius: must be >= 0.01"),
    (
        "trajectory",
        _segment(4, lambda s: s.waypoints.x.pop()),
        "segments[4].waypoints: times, x and y",
    ),
    (
        "trajectory",
        _segment(4, lambda s: s.waypoints.times.__setitem__(2, 0.5)),
        "segments[4].points: times must start at 0 and increase",
    ),
    (
        "trajectory",
        _segment(4, lambda s: s.waypoints.y.__setitem__(1, 9.0)),
        "segments[4].points: implies",
    ),
    (
        "trajectory",
        _segment(4, lambda s: s.waypoints.times.extend([1.0] * 10_000)),
        "segments[4].waypoints: at most 10000 points. Got: 10004",
    ),
    (
        "trajectory",
        lambda m: [m.segments.add().hold.SetInParent() for _ in range(10_000)],
        "trajectory: segments: at most 10000. Got: 10006",
    ),
    (
        "trajectory",
        _segment(5, _set("hold.duration", math.nan)),
        "segments[5].duration: must be finite",
    ),
    ("allocator_state", _pop("slip"), "allocator_state: slip: must have 8 values. Got: 7"),
    (
        "allocator_state",
        _pop("mu_estimate"),
        "allocator_state: mu_estimate: must have 4 values. Got: 3",
    ),
    (
        "allocator_state",
        _append("subset", True),
        "allocator_state: subset: must have 8 values. Got: 9",
    ),
    ("allocator_state", _clear("timings"), "allocator_state: timings: missing"),
    ("allocator_state", _set("timings.latency", math.nan), "timings.latency: must be finite"),
    (
        "allocator_state",
        _set("tracking_error", math.inf),
        "allocator_state: tracking_error: must be finite",
    ),
    ("allocator_state", _set("solve_time", -1.0), "allocator_state: solve_time: must be >= 0.0"),
    ("allocator_state", _clear("estimated_twist_in_body"), "estimated_twist_in_body: missing"),
    ("allocator_state", _set("solver", ""), "allocator_state: solver: missing"),
    ("allocator_states", lambda m: m.ClearField("states"), "allocator_states: states: missing"),
    (
        "allocator_states",
        lambda m: m.states[1].slip.pop(),
        "allocator_states: states[1].slip: must have 8 values. Got: 7",
    ),
    (
        "allocator_states",
        lambda m: m.states[1].ClearField("timings"),
        "allocator_states: states[1].timings: missing",
    ),
    (
        "allocator_states",
        lambda m: setattr(m.states[1], "vehicle", "pcv-2"),
        "allocator_states: states[1].vehicle: must be 'pcv-1', the batch's. Got: 'pcv-2'",
    ),
    (
        "allocator_states",
        lambda m: m.states[0].ClearField("schema_version"),
        "allocator_states: states[0].schema_version: missing",
    ),
    (
        "allocator_states",
        lambda m: setattr(m.states[1], "schema_version", 2),
        "allocator_states: states[1].schema_version: unsupported version 2; this reader knows 1",
    ),
    (
        "allocator_states",
        lambda m: [m.states.add().CopyFrom(m.states[0]) for _ in range(999)],
        "allocator_states: states: must have at most 1000 states. Got: 1001",
    ),
    (
        "mode_request",
        lambda m: m.gains.kp.__setitem__(0, -1.0),
        "mode_request: kp: gains must be >= 0",
    ),
    ("mode_request", lambda m: m.gains.kd.pop(), "mode_request: gains.kd: must have 3 values"),
    (
        "mode_request",
        lambda m: m.gains.kp.__setitem__(1, 1e5),
        "mode_request: kp: gains must be <= 10000",
    ),
    (
        "mode_request",
        lambda m: m.gains.kd.__setitem__(2, 0.0),
        "mode_request: kd: must be > 0 on every axis with kp > 0",
    ),
    ("mode_request", _set("mode", "fast"), "mode_request: mode: must be one of"),
    ("mode_request", _set("solver", "a b"), "mode_request: solver: must match"),
    ("mode_reply", _clear("gains"), "mode_reply: gains: missing"),
    ("mode_reply", _set("mode", ""), "mode_reply: mode: missing"),
]


@pytest.mark.parametrize("sample, edit, reason", BAD, ids=[f"{s}-{r[:40]}" for s, _, r in BAD])
def test_bad_fields_are_rejected_with_the_field_and_the_reason(sample, edit, reason):
    kind = _kind(sample)
    message = to_message(kind, SAMPLES[sample])
    edit(message)
    assert_rejected(kind, message.SerializeToString(), reason)
    with pytest.raises(MessageError, match=re.escape(reason)):
        from_message(kind, message)


@pytest.mark.parametrize(
    "sample, value, reason",
    [
        (
            "encoder_frame",
            SAMPLES["encoder_frame"]._replace(positions=np.zeros(7)),
            "encoder_frame: positions: must have 8 values. Got: 7",
        ),
        (
            "encoder_frame",
            SAMPLES["encoder_frame"]._replace(rates=np.full(8, np.nan)),
            "encoder_frame: rates: must be finite",
        ),
        (
            "encoder_frame",
            SAMPLES["encoder_frame"]._replace(seq=-1),
            "encoder_frame: cannot encode",
        ),
        (
            "encoder_frame",
            SAMPLES["encoder_frame"]._replace(flags=None),
            "encoder_frame: cannot encode",
        ),
        (
            "ground_truth",
            SAMPLES["ground_truth"]._replace(contact_slip=np.zeros((2, 4))),
            "contact_slip: must have shape (4, 2)",
        ),
        (
            "torque_command",
            SAMPLES["torque_command"]._replace(status="great"),
            "status: must be one of optimal",
        ),
        (
            "trajectory",
            SAMPLES["trajectory"]._replace(segments=("line",)),
            "not a trajectory segment",
        ),
        ("trajectory", SAMPLES["trajectory"]._replace(action="insert"), "action: must be one of"),
        (
            "trajectory",
            SAMPLES["trajectory"]._replace(start_pose=None),
            "start_pose_in_world: missing",
        ),
        (
            "mode_reply",
            SAMPLES["mode_reply"]._replace(mode="turbo"),
            "mode_reply: mode: must be one of",
        ),
    ],
)
def test_encode_refuses_what_a_reader_would_reject(sample, value, reason):
    with pytest.raises(MessageError, match=re.escape(reason)):
        encode(_kind(sample), value)


def test_unknown_kinds_and_non_bytes_are_message_errors():
    with pytest.raises(MessageError, match="unknown message kind 'frame'; one of encoder_frame"):
        decode("frame", b"")
    with pytest.raises(MessageError, match="encoder_frame: payload must be bytes. Got: str"):
        decode("encoder_frame", "not bytes")
    with pytest.raises(MessageError, match="expected a pcv.v1.EncoderFrame. Got: TorqueCommand"):
        from_message("encoder_frame", pb.TorqueCommand())


def test_a_reader_bug_still_surfaces_as_a_message_error(monkeypatch):
    def broken(message):
        raise KeyError("oops")

    codec = wire.codec._CODECS["encoder_frame"]
    monkeypatch.setitem(wire.codec._CODECS, "encoder_frame", codec._replace(from_message=broken))
    with pytest.raises(MessageError, match=f"encoder_frame: {GUARD} \\(KeyError") as caught:
        decode("encoder_frame", VERSION_LAST)
    assert isinstance(caught.value.__cause__, KeyError)


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    seq=st.integers(0, 2**64 - 1),
    stamp=st.floats(0.0, wire.MAX_STAMP),
    numbers=st.lists(finite, min_size=16, max_size=16),
    flags=st.lists(st.booleans(), min_size=24, max_size=24),
)
def test_any_finite_frame_survives_the_wire_bit_for_bit(seq, stamp, numbers, flags):
    values = np.array(numbers)
    frame = EncoderFrame(
        "v", seq, stamp, values[:8], values[8:], DriverFlags(*np.reshape(flags, (3, 8)))
    )
    received = decode("encoder_frame", encode("encoder_frame", frame))
    assert (received.seq, received.stamp) == (seq, stamp)
    assert received.positions.tobytes() + received.rates.tobytes() == values.tobytes()
    np.testing.assert_array_equal(np.concatenate(received.flags), flags)


def test_message_error_is_a_pcv_error_and_a_value_error():
    assert issubclass(MessageError, PcvError) and issubclass(MessageError, ValueError)
