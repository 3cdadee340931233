"""Fuzz targets shared by tests/wire/test_fuzz.py (a bounded, derandomized budget) and
bench/fuzz.py (a larger one that counts inputs and crashes).

A target takes one generated input and returns "accepted" or "rejected"; it raises
:class:`Crash` (or lets any other exception out) on a crash. The contract checked:

* ``wire.decode(kind, payload)``: returns a value or raises
  :class:`~allocator.errors.MessageError` and nothing else; the reader-bug guard
  ("could not read the message") counts as a crash. An accepted value re-encodes
  (``encode``), and an accepted trajectory gives finite references.
* ``load_experiment`` / ``load_vehicle`` on mutated TOML text: return or raise
  :class:`~allocator.errors.PcvError` (ConfigError). An accepted experiment builds a
  controller and gives finite references; an accepted vehicle gives a finite
  Jacobian and limits.

Inputs: valid payloads mutated byte-wise (flips, inserts, deletes, duplicated and
spliced chunks, truncations), valid messages mutated field-wise (any scalar or
repeated field set to an extreme: NaN, +-inf, huge, negative, empty, long), random
bytes; TOML text with numbers replaced (huge, negative, zero, nan, inf, ints for
floats), lines deleted, duplicated or swapped, characters and raw bytes inserted.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from hypothesis import strategies as st

from allocator import Controller, load_vehicle, wire
from allocator.control.reference import Reference
from allocator.errors import MessageError, PcvError
from tests.helpers import ROOT
from tests.wire.test_messages import SAMPLES, _kind

EXPERIMENT_TEXT = (ROOT / "configs" / "paper.toml").read_text()
VEHICLE_TEXT = (ROOT / "configs" / "vehicles" / "paper-4pcv.toml").read_text()
GUARD = "could not read the message"
#: an experiment that sets every table and key the loader knows (beside the paper's)
FULL_EXPERIMENT_TEXT = """\
name = "full"
vehicle = "vehicles/paper-4pcv.toml"
duration = 4.0
seed = 3
modes = ["naive", "pd", "pinv", "qp"]

[controller]
kp = [4.0, 4.0, 2.0]
kd = [4.0, 4.0, 2.0]
solver = "osqp"
friction_compensation = true

[controller.estimator]
window = 5
min_volume = 0.05
consensus_factor = 3.0
roll_angle_noise = 0.0001
steer_angle_noise = 0.0001
rate_noise_floor = 0.001
roll_slip_floor = 0.5
steer_slip_floor = 0.5
slip_max = 10.0
length_scale = 0.2

[controller.allocator]
null_space_gain = [1.0, 0.1]
mu = 0.7
time_budget = 0.0005
violation_tolerance = 0.0001
solver_settings = { eps_abs = 1e-8, max_iter = 4000 }

[controller.qp]
tracking = 100.0
effort = 1.0
slip = 20.0
smoothing = 0.01
friction_faces = 8
mu_slip = 1.0
torque_limits = true
slip_memory = 0.999

[trajectory]
start_pose = [1.0, -2.0, 30.0]

[[trajectory.segments]]
kind = "line"
duration = 1.0
speed = 0.3
direction_deg = 45.0
ramp = 0.5

[[trajectory.segments]]
kind = "circle"
duration = 1.0
speed = 0.3
radius = 1.0
direction_deg = 0.0
turn = "right"
ramp = 0.2

[[trajectory.segments]]
kind = "waypoints"
points = [[0.0, 0.0, 0.0], [1.0, 0.2, 0.1], [2.0, 0.5, 0.5]]

[[trajectory.segments]]
kind = "hold"
duration = 0.5

[plant]
physics_dt = 0.001
control_period = 0.002
settle_time = 0.2
initial_pose = [1.0, -2.0, 0.5]
initial_steer = [0.0, 0.1, 0.0, -0.1]
spawn_clearance = 0.002
ground_mu = 1.0
ground_size = 100.0
creep_compliance = 3.5e-5

[motor_driver]
current_time_constant = 0.001
roll_no_load_speed = 50.0
steer_no_load_speed = 50.0
friction = true
watchdog_timeout = 0.05
counts_per_rev = 4096
encoder_noise_std = 0.0001

[terrain]
model = "min"

[[terrain.models]]
model = "uniform"
mu = 0.9

[[terrain.models]]
model = "scripted"
initial_mu = 0.8

[[terrain.models.events]]
time = 1.0
wheel = 2
mu = 0.1
"""


REST = Reference(np.zeros(3), np.zeros(3), np.zeros(3))


class Crash(AssertionError):
    """An input that made a target fail in a way the contract forbids."""


# ---------------------------------------------------------------- message decoders

PAYLOADS = {
    kind: [wire.encode(kind, value) for sample, value in SAMPLES.items() if _kind(sample) == kind]
    for kind in wire.KINDS
}
EXTREME_FLOATS = [
    math.nan,
    math.inf,
    -math.inf,
    1.7976931348623157e308,
    -1e308,
    5e-324,
    -0.0,
    0.0,
    -1.0,
    1e6,
    2.5,
    -1e-9,
    1e300,
]
EXTREME_INTS = [0, 1, -1, 2**31 - 1, -(2**31), 2**32 - 1, 2**63 - 1, -(2**63), 2**64 - 1]


def _byte_mutation(payload: bytes, draw) -> bytes:
    data = bytearray(payload)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(
            st.sampled_from(["flip", "set", "insert", "delete", "duplicate", "truncate", "splice"])
        )
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and data:
            data[at] = draw(st.integers(0, 255))
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=12))
        elif op == "delete":
            del data[at : at + draw(st.integers(1, 16))]
        elif op == "duplicate":
            data[at:at] = data[at : at + draw(st.integers(1, 24))]
        elif op == "truncate":
            del data[at:]
        elif op == "splice":
            other = draw(st.sampled_from([p for ps in PAYLOADS.values() for p in ps]))
            cut = draw(st.integers(0, len(other)))
            data = data[:at] + bytearray(other[cut:])
    return bytes(data)


def _field_mutation(kind: str, payload: bytes, draw) -> bytes:
    """Set a few fields anywhere in the message tree to extreme values."""
    message = wire.codec._CODECS[kind].type()
    message.ParseFromString(payload)
    for _ in range(draw(st.integers(1, 3))):
        holder, field = _pick_field(message, draw)
        if field is not None:
            _set_extreme(holder, field, draw)
    return message.SerializeToString()


def _pick_field(message, draw):
    """A (message, field descriptor) somewhere below ``message``, set messages preferred."""
    holder = message
    for _ in range(4):
        fields = holder.DESCRIPTOR.fields
        if not fields:
            return holder, None
        field = draw(st.sampled_from(list(fields)))
        if field.type != FieldDescriptor.TYPE_MESSAGE:
            return holder, field
        if field.is_repeated:
            items = getattr(holder, field.name)
            if not len(items) or draw(st.booleans()):
                return holder, field
            holder = items[draw(st.integers(0, len(items) - 1))]
        else:
            if draw(st.booleans()) and holder.HasField(field.name):
                holder.ClearField(field.name)
                return holder, None
            holder = getattr(holder, field.name)
    return holder, None


def _scalar(field, draw):
    kind = field.type
    if kind in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        return draw(st.sampled_from(EXTREME_FLOATS) | st.floats(allow_nan=True, width=64))
    if kind == FieldDescriptor.TYPE_BOOL:
        return draw(st.booleans())
    if kind == FieldDescriptor.TYPE_STRING:
        return draw(
            st.sampled_from(["", "qp", "pinv", "x" * 300, "../../etc", "é", "daqp", "a b"])
            | st.text(max_size=20)
        )
    if kind == FieldDescriptor.TYPE_BYTES:
        return draw(st.binary(max_size=20))
    if kind == FieldDescriptor.TYPE_ENUM:
        return draw(st.sampled_from([v.number for v in field.enum_type.values] + [99, -1]))
    signed = kind in (
        FieldDescriptor.TYPE_INT32,
        FieldDescriptor.TYPE_INT64,
        FieldDescriptor.TYPE_SINT32,
        FieldDescriptor.TYPE_SINT64,
        FieldDescriptor.TYPE_SFIXED32,
        FieldDescriptor.TYPE_SFIXED64,
    )
    bits = (
        32
        if kind
        in (
            FieldDescriptor.TYPE_INT32,
            FieldDescriptor.TYPE_UINT32,
            FieldDescriptor.TYPE_SINT32,
            FieldDescriptor.TYPE_FIXED32,
            FieldDescriptor.TYPE_SFIXED32,
        )
        else 64
    )
    low, high = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    return draw(
        st.sampled_from([v for v in EXTREME_INTS if low <= v <= high]) | st.integers(low, high)
    )


def _set_extreme(holder, field, draw) -> None:
    if field.type == FieldDescriptor.TYPE_MESSAGE:  # a repeated message: drop or add one
        items = getattr(holder, field.name)
        if len(items) and draw(st.booleans()):
            del items[draw(st.integers(0, len(items) - 1))]
        else:
            items.add()
        return
    if field.is_repeated:
        values = getattr(holder, field.name)
        del values[:]
        values.extend(
            _scalar(field, draw) for _ in range(draw(st.sampled_from([0, 1, 3, 4, 7, 8, 9, 40])))
        )
        return
    setattr(holder, field.name, _scalar(field, draw))


@st.composite
def payloads(draw, kind: str):
    """Bytes for ``decode(kind, .)``: mutated valid payloads, field-mutated messages,
    random bytes, and valid payloads of other kinds."""
    source = draw(st.sampled_from(["bytes", "fields", "random", "other"]))
    if source == "random":
        return draw(st.binary(max_size=300))
    if source == "other":
        return draw(st.sampled_from([p for k, ps in PAYLOADS.items() if k != kind for p in ps]))
    payload = draw(st.sampled_from(PAYLOADS[kind]))
    if source == "fields":
        return _field_mutation(kind, payload, draw)
    return _byte_mutation(payload, draw)


def decode_target(kind: str, payload: bytes) -> str:
    try:
        value = wire.decode(kind, payload)
    except MessageError as exc:
        if GUARD in str(exc):
            raise Crash(f"reader bug behind the guard: {exc}") from exc
        return "rejected"
    except Exception as exc:
        raise Crash(f"decode raised {type(exc).__name__}: {exc}") from exc
    try:
        wire.encode(kind, value)  # what a reader accepted, a writer can send again
    except Exception as exc:
        raise Crash(f"accepted value does not re-encode: {type(exc).__name__}: {exc}") from exc
    if kind == "trajectory":
        _check_trajectory_update(value)
    return "accepted"


def _check_trajectory_update(update) -> None:
    base = wire.decode("trajectory", PAYLOADS["trajectory"][0]).apply(None)
    try:
        trajectory = update.apply(base)
    except PcvError:
        return
    _check_references(trajectory)


def _check_references(trajectory) -> None:
    duration = trajectory.duration
    for t in (0.0, 1e-3, 0.37 * duration, 0.5 * duration, 0.99 * duration, duration, duration + 1):
        reference = trajectory.reference(t)
        if not all(np.isfinite(part).all() for part in reference):
            raise Crash(f"accepted trajectory gives a non-finite reference at t = {t}: {reference}")


# ---------------------------------------------------------------- config loader

NUMBER_TOKENS = [
    "0",
    "0.0",
    "-1",
    "-0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "1e6",
    "8.0",
    "4",
    "1.0",
    "1",
    "99999999999999999999",
    "9223372036854775807",
    "2.5",
    "1_000",
    "0x10",
    "true",
    '"1.0"',
    "[]",
    "{}",
    "1979-05-27",
]


@st.composite
def toml_texts(draw, text: str):
    """``text`` with a few mutations: numbers replaced, lines deleted, duplicated,
    swapped or truncated, characters inserted; returned as bytes (may be invalid UTF-8)."""
    lines = text.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(
            st.sampled_from(
                [
                    "number",
                    "number",
                    "number",
                    "delete",
                    "duplicate",
                    "swap",
                    "insert",
                    "bytes",
                    "truncate",
                ]
            )
        )
        at = draw(st.integers(0, len(lines) - 1))
        line = lines[at]
        if op == "number":
            tokens = [i for i, part in enumerate(_split(line)) if _is_number(part)]
            if tokens:
                parts = _split(line)
                parts[draw(st.sampled_from(tokens))] = draw(
                    st.sampled_from(NUMBER_TOKENS)
                    | st.floats(allow_nan=False).map(repr)
                    | st.integers(-(2**70), 2**70).map(str)
                )
                lines[at] = "".join(parts)
        elif op == "delete":
            del lines[at]
        elif op == "duplicate":
            lines.insert(at, line)
        elif op == "swap":
            other = draw(st.integers(0, len(lines) - 1))
            lines[at], lines[other] = lines[other], lines[at]
        elif op == "insert":
            cut = draw(st.integers(0, len(line)))
            lines[at] = (
                line[:cut]
                + draw(
                    st.text(max_size=6)
                    | st.sampled_from(
                        ["[", "]", "=", '"', "[[trajectory.segments]]\n", "\n[x]\n", "#", "\\"]
                    )
                )
                + line[cut:]
            )
        elif op == "truncate":
            lines = lines[:at]
        if not lines:
            lines = [""]
    raw = "".join(lines).encode()
    if draw(st.integers(0, 9)) == 0:  # raw bytes, possibly not UTF-8
        cut = draw(st.integers(0, len(raw)))
        raw = raw[:cut] + draw(st.binary(min_size=1, max_size=4)) + raw[cut:]
    return raw


def _split(line: str) -> list[str]:
    """A line cut into number-like tokens and the rest."""
    import re

    return re.split(r"(-?\d[\d.eE+_-]*)", line)


def _is_number(part: str) -> bool:
    return bool(part) and (part[0].isdigit() or (part[0] == "-" and part[1:2].isdigit()))


class LoaderFiles:
    """A scratch folder with an experiment file and its vehicle, rewritten per input."""

    def __init__(self):
        self._folder = tempfile.TemporaryDirectory(prefix="pcv-fuzz-")
        root = Path(self._folder.name)
        (root / "vehicles").mkdir()
        self.experiment = root / "experiment.toml"
        self.vehicle = root / "vehicles" / "paper-4pcv.toml"
        self.vehicle.write_text(VEHICLE_TEXT)

    def close(self) -> None:
        self._folder.cleanup()


def _check_safe(out, vehicle, what: str) -> None:
    if not (np.isfinite(out.torques).all() and np.all(np.abs(out.torques) <= vehicle.torque_max)):
        raise Crash(f"accepted {what} gives unsafe torques {out.torques}")


def experiment_target(files: LoaderFiles, raw: bytes) -> str:
    from pcv_sim.experiment import load_experiment

    files.experiment.write_bytes(raw)
    try:
        experiment = load_experiment(files.experiment)
    except PcvError:
        return "rejected"
    except Exception as exc:
        raise Crash(f"load_experiment raised {type(exc).__name__}: {exc}") from exc
    try:  # accepted: it must be usable
        _check_references(experiment.trajectory)
        start = experiment.trajectory.start_pose
        for mode in experiment.modes:
            controller = Controller.from_settings(
                experiment.vehicle, mode, experiment.settings, pose=start
            )
            for k in range(2):
                _check_safe(
                    controller.step(
                        np.zeros(8),
                        np.full(8, 0.1),
                        1e-3,
                        experiment.trajectory.reference(k * 1e-3),
                    ),
                    experiment.vehicle,
                    "experiment",
                )
    except Crash:
        raise
    except Exception as exc:
        raise Crash(f"accepted experiment is unusable: {type(exc).__name__}: {exc}") from exc
    return "accepted"


def vehicle_target(files: LoaderFiles, raw: bytes) -> str:
    files.vehicle.write_bytes(raw)
    try:
        vehicle = load_vehicle(files.vehicle)
    except PcvError:
        return "rejected"
    except Exception as exc:
        raise Crash(f"load_vehicle raised {type(exc).__name__}: {exc}") from exc
    finally:
        files.vehicle.write_text(VEHICLE_TEXT)  # the experiment target's vehicle
    try:
        jac = vehicle.jacobian(np.array([0.3, -1.0, 2.0, 0.0]))
        values = np.concatenate(
            [
                jac.ravel(),
                vehicle.torque_max,
                vehicle.normal_load_static,
                vehicle.friction_torque(np.full(8, 0.5)),
            ]
        )
        if not np.isfinite(values).all():
            raise Crash("accepted vehicle gives non-finite kinematics, limits or loads")
        vehicle.inertias  # noqa: B018
        _check_safe(
            Controller(vehicle, "qp").step(np.zeros(8), np.full(8, 0.1), 1e-3, REST),
            vehicle,
            "vehicle",
        )
    except Crash:
        raise
    except Exception as exc:
        raise Crash(f"accepted vehicle is unusable: {type(exc).__name__}: {exc}") from exc
    return "accepted"
