"""A catalogue of bad inputs at the library API, the config files and the
trajectories, by class, each with the typed error it must raise and a text the
message must contain (the argument, key or value it names).

Shared by tests/test_validation.py (every case must be rejected so) and
bench/reliability_inputs.py (counts the cases per class for docs/reliability.md).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from allocator import (
    Allocator,
    AllocatorConfig,
    ComputedTorqueLaw,
    Controller,
    Gains,
    QpWeights,
    Reference,
    SlipEstimator,
    load_vehicle,
)
from allocator.config import Table
from allocator.control import trajectory
from allocator.control.trajectory import (
    Circle,
    Hold,
    Line,
    Sine,
    Trajectory,
    Waypoints,
    trajectory_from_table,
)
from allocator.errors import ConfigError, InputError, UnknownModeError, UnknownSolverError
from allocator.estimation.estimator import EstimatorConfig
from tests.helpers import ROOT, VEHICLE_PATH

MAX_SEGMENTS = getattr(trajectory, "MAX_SEGMENTS", 10_000)  # (runs on older trees too)

VEHICLE = load_vehicle(VEHICLE_PATH)
EXPERIMENT_TEXT = (
    (ROOT / "configs" / "paper.toml")
    .read_text()
    .replace('vehicle = "vehicles/paper-4pcv.toml"', f'vehicle = "{VEHICLE_PATH}"')
)
VEHICLE_TEXT = VEHICLE_PATH.read_text()
NAN, INF = math.nan, math.inf
REST = Reference(np.zeros(3), np.zeros(3), np.zeros(3))

CLASSES = (
    "wrong size",
    "NaN / inf",
    "out of range",
    "wrong type",
    "unknown mode or backend",
    "trajectory beyond the vehicle's limits",
    "bad config file",
)


class Case(NamedTuple):
    klass: str
    label: str
    call: Callable[[], object]
    error: type
    names: str  # the message contains this (argument, key or value)


CASES: list[Case] = []


def case(klass, label, call, error=InputError, names=None):
    CASES.append(Case(klass, label, call, error, names if names is not None else label.split()[0]))


_ALLOCATORS = {}


def allocate(mode="qp", solver="daqp", **arguments):
    """Allocator.allocate with good defaults and ``arguments`` replaced."""
    if (mode, solver) not in _ALLOCATORS:
        _ALLOCATORS[mode, solver] = Allocator(VEHICLE, mode, solver)
    good = dict(
        wrench=np.array([10.0, 0.0, 1.0]),
        steer=np.zeros(4),
        slip=np.zeros(8),
        normal_load=None,
        feedforward=None,
    )
    return lambda: _ALLOCATORS[mode, solver].allocate(**{**good, **arguments})


_CONTROLLER = {}


def step(**arguments):
    """Controller.step with a good frame and ``arguments`` replaced; ``call(backend)``
    steps a controller of that backend (None: the default one)."""

    def call(backend=None):
        if backend not in _CONTROLLER:
            extra = {} if backend is None else {"backend": backend}
            _CONTROLLER[backend] = Controller(VEHICLE, "qp", **extra)
        good = dict(q=np.zeros(8), qdot=np.full(8, 0.1), dt=1e-3, reference=REST)
        return _CONTROLLER[backend].step(**{**good, **arguments})

    call.steps_a_controller = True
    return call


def estimate(**arguments):
    good = dict(q=np.zeros(8), qdot=np.zeros(8), dt=1e-3)
    return lambda: SlipEstimator(VEHICLE).update(**{**good, **arguments})


def law(**arguments):
    good = dict(
        reference=REST,
        pose=np.zeros(3),
        twist_body=np.zeros(3),
        steer=np.zeros(4),
        joint_rate=np.zeros(8),
    )
    return lambda: ComputedTorqueLaw(VEHICLE).compute(**{**good, **arguments})


def vehicle_with(**fields):
    return lambda: dataclasses.replace(VEHICLE, **fields)


def segments(*tables, start=None):
    data = {"segments": list(tables)} | ({"start_pose": start} if start is not None else {})
    return lambda: trajectory_from_table(Table(data, "exp.toml", "trajectory."))


_SCRATCH = tempfile.TemporaryDirectory(prefix="pcv-bad-")  # removed at exit
_WRITTEN = [0]


def _write(text: str | bytes, name: str) -> Path:
    _WRITTEN[0] += 1
    path = Path(_SCRATCH.name) / f"{_WRITTEN[0]}-{name}"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def experiment_file(
    old: str | None = None, new: str = "", append: str = "", raw: bytes | None = None
):
    """load_experiment on the paper's file with ``old`` replaced by ``new`` (or raw bytes)."""

    def call():
        from pcv_sim.experiment import load_experiment

        if raw is not None:
            return load_experiment(_write(raw, "exp.toml"))
        if old is not None and old not in EXPERIMENT_TEXT:
            raise AssertionError(f"the edit does not apply: {old!r}")
        text = EXPERIMENT_TEXT.replace(old, new, 1) if old is not None else EXPERIMENT_TEXT
        return load_experiment(_write(text + append, "exp.toml"))

    return call


def vehicle_file(old: str, new: str):
    def call():
        if old not in VEHICLE_TEXT:
            raise AssertionError(f"the edit does not apply: {old!r}")
        return load_vehicle(_write(VEHICLE_TEXT.replace(old, new, 1), "vehicle.toml"))

    return call


# ---------------------------------------------------------------- wrong size
K = "wrong size"
case(K, "wrench (4,)", allocate(wrench=np.zeros(4)))
case(K, "wrench scalar", allocate(wrench=1.0))
case(K, "steer (3,)", allocate(steer=np.zeros(3)))
case(K, "steer (4, 1)", allocate(steer=np.zeros((4, 1))))
case(K, "slip (7,)", allocate(slip=np.zeros(7)))
case(K, "normal_load (5,)", allocate(normal_load=np.ones(5)))
case(K, "feedforward (9,)", allocate(feedforward=np.zeros(9)))
case(K, "wrench (0,) pinv", allocate("pinv", wrench=[]), names="wrench")
case(K, "q (7,)", step(q=np.zeros(7)))
case(K, "qdot (9,)", step(qdot=np.zeros(9)))
case(K, "reference.pose (2,)", step(reference=Reference(np.zeros(2), np.zeros(3), np.zeros(3))))
case(
    K,
    "reference.acceleration (4,)",
    step(reference=Reference(np.zeros(3), np.zeros(3), np.zeros(4))),
)
case(K, "reference of 2 fields", step(reference=(np.zeros(3), np.zeros(3))), names="reference")
case(K, "qdot (7,) estimator", estimate(qdot=np.zeros(7)), names="qdot")
case(K, "pose (2,) law", law(pose=np.zeros(2)), names="pose")
case(K, "steer (5,) jacobian", lambda: VEHICLE.jacobian(np.zeros(5)), names="steer")
case(K, "kp (2,)", lambda: Gains(kp=(1.0, 2.0)))
case(K, "null_space_gain (3,)", lambda: AllocatorConfig(null_space_gain=(1, 1, 1)))
case(K, "start_pose (2,)", lambda: Trajectory([Hold(1.0)], (0.0, 0.0)))
case(K, "caster_angles (3,)", vehicle_with(caster_angles=(0.0, 1.0, 2.0)))
case(K, "points (2, 3)", lambda: Waypoints((0.0, 1.0), ((0, 0, 0), (1, 1, 1))), names="points")

# ---------------------------------------------------------------- NaN / inf
K = "NaN / inf"
for value, text in ((NAN, "nan"), (INF, "inf"), (-INF, "-inf")):
    case(K, f"wrench {text}", allocate(wrench=[value, 0.0, 0.0]))
    case(K, f"steer {text}", allocate("pinv", steer=[0.0, value, 0.0, 0.0]))
    case(K, f"slip {text}", allocate(slip=np.full(8, value)))
    case(K, f"q {text}", step(q=np.full(8, value)))
    case(K, f"qdot {text}", step(qdot=np.full(8, value)))
    case(K, f"dt {text}", step(dt=value))
    case(
        K,
        f"reference.velocity {text}",
        step(reference=Reference(np.zeros(3), np.full(3, value), np.zeros(3))),
    )
    case(K, f"t {text}", lambda v=value: Trajectory([Hold(1.0)]).reference(v))
case(K, "normal_load nan", allocate(normal_load=[NAN, 1, 1, 1]))
case(K, "feedforward inf", allocate("pinv", feedforward=np.full(8, INF)))
case(K, "dt nan estimator", estimate(dt=NAN), names="dt")
case(K, "twist_body inf law", law(twist_body=[INF, 0, 0]), names="twist_body")
case(K, "mu nan", lambda: AllocatorConfig(mu=NAN))
case(K, "time_budget inf", lambda: AllocatorConfig(time_budget=INF))
case(K, "effort nan", lambda: QpWeights(effort=NAN))
case(K, "kd inf", lambda: Gains(kd=(INF, 1.0, 1.0)))
case(K, "consensus_factor nan", lambda: EstimatorConfig(consensus_factor=NAN))
case(K, "speed nan", lambda: Line(1.0, NAN))
case(K, "start_pose inf", lambda: Trajectory([Hold(1.0)], (0.0, INF, 0.0)))
case(K, "mu inf vehicle", vehicle_with(mu=INF), names="mu")
case(K, "total_mass nan", vehicle_with(total_mass=NAN))
case(K, "hold_growth nan", lambda: EstimatorConfig(hold_growth=NAN))

# ---------------------------------------------------------------- out of range
K = "out of range"
for dt in (-1e-3, 0.0, 1e-12, 1e5):
    case(K, f"dt {dt:g}", step(dt=dt))
case(K, "dt -1e-3 estimator", estimate(dt=-1e-3), names="dt")
case(K, "dt 1e300 estimator", estimate(dt=1e300), names="dt")
case(K, "qdot 1e5 rad/s", step(qdot=np.full(8, 1e5)))
case(K, "normal_load -1", allocate(normal_load=[-1.0, 1, 1, 1]))
for mu in (0.0, -0.5, 11.0):
    case(K, f"mu {mu:g}", lambda m=mu: AllocatorConfig(mu=m))
case(K, "null_space_gain -1", lambda: AllocatorConfig(null_space_gain=(-1.0, 0.1)))
case(K, "kp -1", lambda: Gains(kp=(-1.0, 4.0, 4.0)))
case(K, "kp 1e300", lambda: Gains(kp=(1e300, 4.0, 4.0)), names="kp")  # issue 14
case(K, "kd 1e5", lambda: Gains(kd=(4.0, 1e5, 4.0)), names="kd")
case(K, "kd 0 with kp 4", lambda: Gains(kd=(4.0, 0.0, 4.0)), names="kd")
case(K, "tracking 1e300", lambda: QpWeights(tracking=1e300))
case(K, "smoothing 1e12", lambda: QpWeights(smoothing=1e12))
case(K, "null_space_gain 1e9", lambda: AllocatorConfig(null_space_gain=(1e9, 0.1)))
case(K, "window 10**9", lambda: EstimatorConfig(window=10**9))
case(K, "spike_gate 1e300", lambda: EstimatorConfig(spike_gate=1e300))
case(K, "time_budget -1", lambda: AllocatorConfig(time_budget=-1.0))
case(K, "violation_tolerance -1", lambda: AllocatorConfig(violation_tolerance=-1.0))
case(K, "slip_memory 1", lambda: QpWeights(slip_memory=1.0))
case(K, "tracking 0", lambda: QpWeights(tracking=0.0))
case(K, "friction_faces 5", lambda: QpWeights(friction_faces=5))
case(K, "window 0", lambda: EstimatorConfig(window=0))
case(K, "hold_time -1", lambda: EstimatorConfig(hold_time=-1.0))
case(K, "hold_time 1e3", lambda: EstimatorConfig(hold_time=1e3))
case(K, "hold_gate 0", lambda: EstimatorConfig(hold_gate=0.0))
case(K, "hold_growth 0.5", lambda: EstimatorConfig(hold_growth=0.5))
case(K, "hold_growth 100", lambda: EstimatorConfig(hold_growth=100.0))
case(K, "hold_cap 0.5", lambda: EstimatorConfig(hold_cap=0.5))
case(K, "hold_cap 1e4", lambda: EstimatorConfig(hold_cap=1e4))
case(K, "window_speed_noise 0", lambda: EstimatorConfig(window_speed_noise=0.0))
case(K, "min_volume 1", lambda: EstimatorConfig(min_volume=1.0))
case(K, "roll_torque_max -20 N m", vehicle_with(roll_torque_max=-20.0))
case(K, "steer_torque_max 0 N m", vehicle_with(steer_torque_max=0.0))
case(K, "wheel_radius 0 m", vehicle_with(wheel_radius=0.0))
case(K, "mu 0 vehicle", vehicle_with(mu=0.0), names="mu")
case(K, "roll_viscous -1", vehicle_with(roll_viscous=-1.0))
case(K, "counts_per_rev 0", vehicle_with(counts_per_rev=0))
case(K, "caster_distance 1e-320 m", vehicle_with(caster_distance=1e-320))
case(
    K,
    "osqp eps_abs -1",
    lambda: Allocator(VEHICLE, "qp", "osqp", AllocatorConfig(solver_settings={"eps_abs": -1.0})),
    names="solver_settings",
)
case(K, "duration -1 s", lambda: Hold(-1.0))
case(K, "duration 0 s", lambda: Line(0.0, 0.1))
case(K, "duration 1e7 s", lambda: Line(1e7, 0.1))
case(K, "ramp beyond duration", lambda: Line(1.0, 0.1, 0.0, 2.0), names="ramp")
case(K, "radius 1e-3 m", lambda: Circle(1.0, 0.01, 1e-3))
case(K, "wavelength 0 m", lambda: Sine(1.0, 0.1, 0.1, 0.0))
case(K, "amplitude -1 m", lambda: Sine(1.0, 0.1, -1.0, 1.0))
case(
    K,
    "points times decreasing",
    lambda: Waypoints((0.0, 2.0, 1.0), ((0, 0), (0.1, 0), (0.2, 0))),
    names="points",
)
case(K, "points 1 point", lambda: Waypoints((0.0,), ((0, 0),)), names="points")
case(
    K,
    "points too many",
    lambda: Waypoints(tuple(map(float, range(10_001))), ((0.0, 0.0),) * 10_001),
    names="points",
)
case(K, "segments none", lambda: Trajectory([]), names="segments")
case(K, "segments too many", lambda: Trajectory([Hold(1.0)] * (MAX_SEGMENTS + 1)), names="segments")

# ---------------------------------------------------------------- wrong type
K = "wrong type"
case(K, "wrench 'abc'", allocate(wrench="abc"))
case(K, "smooth_rates 1", lambda: EstimatorConfig(smooth_rates=1))
case(K, "steer None", allocate(steer=None))
case(K, "slip dict", allocate(slip={"a": 1}))
case(K, "dt '1e-3'", step(dt="1e-3"))
case(K, "dt True", step(dt=True))
case(K, "reference None", step(reference=None))
case(K, "t 'now'", lambda: Trajectory([Hold(1.0)]).reference("now"))
case(K, "effort '2'", lambda: QpWeights(effort="2"))
case(K, "slip True", lambda: QpWeights(slip=True))
case(K, "friction_faces 8.0", lambda: QpWeights(friction_faces=8.0))
case(K, "torque_limits 'yes'", lambda: QpWeights(torque_limits="yes"))
case(K, "solver_settings list", lambda: AllocatorConfig(solver_settings=[1, 2]))
case(K, "weights dict", lambda: AllocatorConfig(weights={"tracking": 1.0}))
case(K, "time_budget '1ms'", lambda: AllocatorConfig(time_budget="1ms"))
case(K, "window 2.0", lambda: EstimatorConfig(window=2.0))
case(K, "segments[0] 'line'", lambda: Trajectory(["line"]))
case(K, "left 'yes'", lambda: Circle(1.0, 0.1, 1.0, 0.0, "yes"))
case(K, "counts_per_rev 4096.0", vehicle_with(counts_per_rev=4096.0))
case(K, "mu '0.8' vehicle", vehicle_with(mu="0.8"), names="mu")

# ---------------------------------------------------------------- unknown mode or backend
K = "unknown mode or backend"
case(K, "mode 'lqr'", lambda: Allocator(VEHICLE, "lqr"), UnknownModeError, "'lqr'")
case(K, "mode None", lambda: Allocator(VEHICLE, None), UnknownModeError, "None")
case(K, "mode ['qp']", lambda: Allocator(VEHICLE, ["qp"]), UnknownModeError, "['qp']")
case(K, "controller mode 'mpc'", lambda: Controller(VEHICLE, "mpc"), UnknownModeError, "'mpc'")
case(
    K,
    "switch to mode 'QP'",
    lambda: Controller(VEHICLE, "pinv").switch("QP"),
    UnknownModeError,
    "'QP'",
)
case(
    K,
    "solver 'nosuchsolver'",
    lambda: Allocator(VEHICLE, "qp", "nosuchsolver"),
    UnknownSolverError,
    "'nosuchsolver'",
)
case(
    K,
    "solver 'gurobi' (not installed)",
    lambda: Allocator(VEHICLE, "qp", "gurobi"),
    UnknownSolverError,
    "'gurobi'",
)
case(
    K, "solver ['daqp']", lambda: Allocator(VEHICLE, "qp", ["daqp"]), UnknownSolverError, "['daqp']"
)
case(
    K,
    "controller solver 'cplex'",
    lambda: Controller(VEHICLE, "qp", solver="cplex"),
    UnknownSolverError,
    "'cplex'",
)
case(
    K,
    "controller backend 'cuda'",
    lambda: Controller(VEHICLE, "qp", backend="cuda"),
    InputError,
    "'cuda'",
)
case(
    K,
    "daqp setting 'tolerance'",
    lambda: Allocator(VEHICLE, "qp", "daqp", AllocatorConfig(solver_settings={"tolerance": 1})),
    InputError,
    "'tolerance'",
)

# ---------------------------------------------------------------- trajectory beyond the limits
K = "trajectory beyond the vehicle's limits"
case(K, "speed 2.5 m/s", lambda: Line(1.0, 2.5))
case(
    K,
    "speed 2.0 m/s sine amplitude 1 m wavelength 2 m (peak 6.4 m/s)",
    lambda: Sine(10.0, 2.0, 1.0, 2.0),
    names="amplitude",
)
case(
    K,
    "amplitude 0.3 m wavelength 0.5 m at 1 m/s (lateral 47 m/s^2)",
    lambda: Sine(10.0, 0.5, 0.3, 0.5),
    names="amplitude",
)
case(
    K, "radius 0.5 m at 2 m/s (centripetal 8 m/s^2)", lambda: Circle(5.0, 2.0, 0.5), names="radius"
)
case(K, "ramp 0.2 s to 2 m/s (15 m/s^2)", lambda: Line(5.0, 2.0, 0.0, 0.2), names="ramp")
case(K, "points 10 m in 1 s", lambda: Waypoints((0.0, 1.0), ((0, 0), (10.0, 0))), names="points")
case(
    K,
    "points 0.5 m in 0.5 s and back (acceleration)",
    lambda: Waypoints((0.0, 0.5, 1.0), ((0, 0), (0.5, 0), (0.0, 0))),
    names="points",
)
case(
    K,
    "config speed 5 m/s",
    segments({"kind": "line", "duration": 2.0, "speed": 5.0}),
    ConfigError,
    "trajectory.segments[0].speed",
)
case(
    K,
    "config circle radius 0.1 m at 1 m/s",
    segments({"kind": "circle", "duration": 2.0, "speed": 1.0, "radius": 0.1}),
    ConfigError,
    "trajectory.segments[0].radius",
)
case(
    K,
    "config ramp 0.1 s",
    segments({"kind": "line", "duration": 2.0, "speed": 1.0, "ramp": 0.1}),
    ConfigError,
    "trajectory.segments[0].ramp",
)
case(
    K,
    "config waypoints 3 m/s",
    segments({"kind": "waypoints", "points": [[0, 0, 0], [1, 3, 0]]}),
    ConfigError,
    "trajectory.segments[0].points",
)
case(
    K,
    "config sine amplitude",
    segments({"kind": "sine", "duration": 5.0, "speed": 1.0, "amplitude": 1.0, "wavelength": 1.0}),
    ConfigError,
    "trajectory.segments[0].amplitude",
)


def _wire_trajectory(segment):
    from allocator import wire
    from pcv_proto import pcv_pb2 as pb

    def call():
        message = pb.Trajectory(
            schema_version=1, action=pb.TRAJECTORY_ACTION_REPLACE, start_pose_in_world=pb.Pose2D()
        )
        message.segments.add().CopyFrom(segment())
        return wire.decode("trajectory", message.SerializeToString())

    return call


def _wire_circle():
    from pcv_proto import pcv_pb2 as pb

    return pb.Segment(
        circle=pb.CircleSegment(duration=2.0, speed=1.5, radius=0.2, turn=pb.TURN_LEFT)
    )


def _wire_line():
    from pcv_proto import pcv_pb2 as pb

    return pb.Segment(line=pb.LineSegment(duration=2.0, speed=1.0, ramp=0.05))


from allocator.errors import MessageError  # noqa: E402

case(
    K,
    "wire circle 1.5 m/s radius 0.2 m",
    _wire_trajectory(_wire_circle),
    MessageError,
    "segments[0].radius",
)
case(K, "wire line ramp 0.05 s", _wire_trajectory(_wire_line), MessageError, "segments[0].ramp")

# ---------------------------------------------------------------- bad config file
K = "bad config file"
case(
    K,
    "no such file",
    lambda: load_vehicle(ROOT / "configs" / "nope.toml"),
    ConfigError,
    "no such file",
)
case(K, "a folder", lambda: load_vehicle(ROOT / "configs"), ConfigError, "cannot read")
case(K, "not UTF-8", experiment_file(raw=b'name = "\xff\xfe"\n'), ConfigError, "not UTF-8")
case(K, "not TOML", experiment_file(raw=b"[trajectory\nkind = 1\n"), ConfigError, "not valid TOML")
case(
    K,
    "nested too deeply",
    experiment_file(raw=b"x = " + b"[" * 5000 + b"]" * 5000),
    ConfigError,
    "<file>",
)
case(
    K,
    "unknown key",
    vehicle_file("wheel_radius = 0.055", "wheel_raduis = 0.055"),
    ConfigError,
    "geometry.wheel_raduis",
)
case(K, "missing key", vehicle_file("mu = 0.8", ""), ConfigError, "contact.mu")
case(
    K,
    "wheel_radius -0.055",
    vehicle_file("wheel_radius = 0.055", "wheel_radius = -0.055"),
    ConfigError,
    "geometry.wheel_radius",
)
case(K, "mu 0", vehicle_file("mu = 0.8", "mu = 0.0"), ConfigError, "contact.mu")
case(K, "mu nan", vehicle_file("mu = 0.8", "mu = nan"), ConfigError, "contact.mu")
case(K, "mu 50", vehicle_file("mu = 0.8", "mu = 50.0"), ConfigError, "contact.mu")
case(
    K,
    "roll_torque_max -20",
    vehicle_file("roll_torque_max = 20.0", "roll_torque_max = -20.0"),
    ConfigError,
    "motors.roll_torque_max",
)
case(
    K,
    "roll_torque_max 1e9",
    vehicle_file("roll_torque_max = 20.0", "roll_torque_max = 1e9"),
    ConfigError,
    "motors.roll_torque_max",
)
case(
    K,
    "total mass 1e300 kg",
    vehicle_file("total = 230.0", "total = 1e300"),
    ConfigError,
    "mass.total",
)
case(
    K,
    "wheel_radius '0.055'",
    vehicle_file("wheel_radius = 0.055", 'wheel_radius = "0.055"'),
    ConfigError,
    "geometry.wheel_radius",
)
case(
    K,
    "counts_per_rev 4096.5",
    vehicle_file("counts_per_rev = 163840", "counts_per_rev = 4096.5"),
    ConfigError,
    "encoders.counts_per_rev",
)
case(
    K,
    "caster angles repeated",
    vehicle_file("[45.0, 135.0, 225.0, 315.0]", "[45.0, 45.0, 225.0, 315.0]"),
    ConfigError,
    "geometry.caster_angles_deg",
)
case(
    K,
    "modes unknown",
    experiment_file('modes = ["naive", "pd", "pinv", "qp"]', 'modes = ["lqr"]'),
    ConfigError,
    "modes",
)
case(
    K,
    "modes repeated",
    experiment_file('modes = ["naive", "pd", "pinv", "qp"]', 'modes = ["qp", "qp"]'),
    ConfigError,
    "modes",
)
case(
    K,
    "duration -1 s",
    experiment_file("seed = 1", "seed = 1\nduration = -1.0"),
    ConfigError,
    "duration",
)
case(
    K,
    "duration 1e9 s",
    experiment_file("seed = 1", "seed = 1\nduration = 1e9"),
    ConfigError,
    "duration",
)
case(K, "seed -1", experiment_file("seed = 1", "seed = -1"), ConfigError, "seed")
case(
    K,
    "name '../../etc'",
    experiment_file('name = "paper"', 'name = "../../etc"'),
    ConfigError,
    "name",
)
case(
    K,
    "vehicle missing file",
    experiment_file(f'vehicle = "{VEHICLE_PATH}"', 'vehicle = "nope.toml"'),
    ConfigError,
    "vehicle",
)
case(
    K,
    "solver 'cplex'",
    experiment_file('solver = "daqp"', 'solver = "cplex"'),
    ConfigError,
    "controller.solver",
)
case(
    K,
    "backend 'cuda'",
    experiment_file('solver = "daqp"', 'solver = "daqp"\nbackend = "cuda"'),
    ConfigError,
    "controller.backend",
)
case(
    K,
    "kp 2 entries",
    experiment_file("kp = [4.0, 4.0, 4.0]", "kp = [4.0, 4.0]"),
    ConfigError,
    "controller.kp",
)
case(
    K,
    "kp negative",
    experiment_file("kp = [4.0, 4.0, 4.0]", "kp = [-4.0, 4.0, 4.0]"),
    ConfigError,
    "kp",
)
case(
    K,
    "kp 1e300",
    experiment_file("kp = [4.0, 4.0, 4.0]", "kp = [1e300, 4.0, 4.0]"),
    ConfigError,
    "controller.kp",
)
case(
    K,
    "qp tracking 1e300",
    experiment_file(append="\n[controller.qp]\ntracking = 1e300\n"),
    ConfigError,
    "controller.qp.tracking",
)
case(
    K,
    "estimator window 10**9",
    experiment_file(append="\n[controller.estimator]\nwindow = 1000000000\n"),
    ConfigError,
    "controller.estimator.window",
)
case(
    K,
    "qp friction_faces 5",
    experiment_file(append="\n[controller.qp]\nfriction_faces = 5\n"),
    ConfigError,
    "controller.qp.friction_faces",
)
case(
    K,
    "qp friction_faces 8.0",
    experiment_file(append="\n[controller.qp]\nfriction_faces = 8.0\n"),
    ConfigError,
    "controller.qp.friction_faces",
)
case(
    K,
    "qp effort '1'",
    experiment_file(append='\n[controller.qp]\neffort = "1"\n'),
    ConfigError,
    "controller.qp.effort",
)
case(
    K,
    "allocator mu 0",
    experiment_file(append="\n[controller.allocator]\nmu = 0.0\n"),
    ConfigError,
    "controller.allocator.mu",
)
case(
    K,
    "allocator solver_settings list",
    experiment_file(append="\n[controller.allocator]\nsolver_settings = [1]\n"),
    ConfigError,
    "controller.allocator.solver_settings",
)
case(
    K,
    "allocator solver_settings unknown",
    experiment_file(append="\n[controller.allocator]\nsolver_settings = { tolerance = 1e-6 }\n"),
    ConfigError,
    "controller.allocator.solver_settings",
)
case(
    K,
    "wheel_radius 1e-320",
    vehicle_file("wheel_radius = 0.055", "wheel_radius = 1e-320"),
    ConfigError,
    "geometry.wheel_radius",
)
case(
    K,
    "osqp solver_settings eps_abs -1",
    experiment_file(
        'solver = "daqp"',
        'solver = "osqp"',
        append="\n[controller.allocator]\nsolver_settings = { eps_abs = -1.0 }\n",
    ),
    ConfigError,
    "controller.allocator.solver_settings",
)
case(
    K,
    "estimator window 0",
    experiment_file(append="\n[controller.estimator]\nwindow = 0\n"),
    ConfigError,
    "controller.estimator.window",
)
case(
    K,
    "plant physics_dt 0",
    experiment_file("physics_dt = 0.001", "physics_dt = 0.0"),
    ConfigError,
    "plant.physics_dt",
)
case(K, "terrain mu -1", experiment_file("mu = 0.4", "mu = -1.0"), ConfigError, "terrain.models")
case(
    K,
    "segment kind 'spiral'",
    experiment_file('kind = "sine"', 'kind = "spiral"'),
    ConfigError,
    "trajectory.segments[0].kind",
)
case(
    K,
    "segment duration nan",
    experiment_file("duration = 50.0", "duration = nan"),
    ConfigError,
    "trajectory.segments[0].duration",
)
