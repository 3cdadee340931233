"""The plant's compiled backend (pcv_sim._plant) is bit-identical to the Python reference:
the whole plant on recorded closed-loop commands for every case of
tests/sim/plant_reference.py (both backends against the digests the plant's first,
pure Python implementation wrote), and the drivers and encoders alone on random inputs
(NaN, infinities, ties, signed zeros)."""

import math

import numpy as np
import pytest

from allocator.errors import InputError, PlantError
from allocator.model.vehicle import load_vehicle
from pcv_sim.compiled_plant import CompiledEncoder, CompiledMotorDriver
from pcv_sim.encoder import Encoder
from pcv_sim.motor_driver import MotorDriver, MotorDriverConfig
from pcv_sim.plant import PLANT_BACKENDS
from tests.helpers import VEHICLE_PATH
from tests.sim.plant_reference import CASES, digests, lossy, outputs, read_reference

VEHICLE = load_vehicle(VEHICLE_PATH)


def bits(value: object) -> np.ndarray:
    """The float64 bit patterns (so that -0.0 != 0.0 and NaN payloads count)."""
    return np.ascontiguousarray(value, dtype=np.float64).view(np.uint64)


@pytest.mark.dart
@pytest.mark.parametrize("name", list(CASES))
def test_both_backends_reproduce_the_reference_outputs_bit_for_bit(name):
    commands, reference = read_reference()
    streams = {backend: outputs(CASES[name], commands, backend) for backend in PLANT_BACKENDS}
    python, compiled = streams["python"], streams["compiled"]
    assert python.keys() == compiled.keys() == reference[name].keys()
    for key in python:
        np.testing.assert_array_equal(bits(compiled[key]), bits(python[key]), err_msg=key)
    for backend, values in streams.items():
        differing = [k for k, d in digests(values).items() if d != reference[name][k]]
        assert differing == [], f"{backend}: {differing} differ from the reference"


@pytest.mark.dart
def test_an_unknown_backend_is_a_named_input_error():
    from pcv_sim.dart_plant import DartPlant

    with pytest.raises(InputError, match="backend") as info:
        DartPlant(VEHICLE, backend="fortran")
    assert info.value.argument == "backend"


@pytest.mark.dart
@pytest.mark.parametrize("backend", PLANT_BACKENDS)
def test_a_diverged_state_is_a_plant_error_on_both_backends(backend):
    from pcv_sim.dart_plant import DartPlant

    plant = DartPlant(VEHICLE, backend=backend)
    plant.reset()
    q = plant.skeleton.getPositions()
    q[4] = 1e200  # finite, but its square is not (DART replaces a NaN state)
    plant.skeleton.setPositions(q)
    with pytest.raises(PlantError, match="diverged at t = 0.0010 s: non-finite state"):
        plant.step(np.zeros(8))
    plant.close()


def _driver_pair(config: MotorDriverConfig, vehicle=VEHICLE):
    return MotorDriver(vehicle, config), CompiledMotorDriver(vehicle, config)


@pytest.mark.parametrize(
    "config, vehicle",
    [
        (MotorDriverConfig(), VEHICLE),
        (MotorDriverConfig(friction=False, current_time_constant=0.0), VEHICLE),
        (MotorDriverConfig(roll_no_load_speed=math.inf, watchdog_timeout=math.inf), VEHICLE),
        (MotorDriverConfig(roll_no_load_speed=2.0, steer_no_load_speed=1.0), lossy(VEHICLE)),
    ],
    ids=["default", "no-friction-no-lag", "no-back-emf-no-watchdog", "custom-friction"],
)
def test_compiled_drivers_equal_the_reference_on_random_inputs(config, vehicle):
    reference, compiled = _driver_pair(config, vehicle)
    rng = np.random.default_rng(11)
    specials = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e300, -5e-324]
    stamp = 0.0
    for k in range(3000):
        if k % 7 == 0:  # a command, now and then; long silences trip the watchdog
            torque = rng.normal(0.0, 15.0, 8)
            reference.command(torque, stamp)
            compiled.command(torque, stamp)
        if k % 500 == 499:
            reference.reset(stamp)
            compiled.reset(stamp)
        rates = rng.normal(0.0, 30.0, 8) * rng.choice([0.01, 1.0, 5.0])
        if k % 11 == 0:
            rates[rng.integers(8)] = specials[k % len(specials)]
        dt = 1e-3 if k < 2000 else 5e-4  # a dt change: a new lag factor
        with np.errstate(all="ignore"):
            expected = reference.step_values(rates.tolist(), stamp, dt)
            got = compiled.step_values(rates.tolist(), stamp, dt)
        np.testing.assert_array_equal(bits(got), bits(expected), err_msg=f"step {k}")
        np.testing.assert_array_equal(bits(compiled.motor_torque), bits(reference.motor_torque))
        if k % 3 == 0:
            a, b = reference.take_flags(), compiled.take_flags()
            assert a is b  # the shared instance of the same flags
        stamp += 0.0173 if k % 97 == 0 else dt


def test_compiled_driver_step_writes_dart_order_and_checks_its_inputs():
    reference, compiled = _driver_pair(MotorDriverConfig())
    dofs = [6 + j for j in range(8)][::-1]  # any order of the joint dofs, 6 free dofs first
    drive = compiled.map_dofs(dofs, 14, 1e-3)
    torque = np.linspace(-3.0, 3.0, 8)
    reference.command(torque, 0.0)
    compiled.command(torque, 0.0)
    qdot = np.arange(14.0) - 7.0
    forces = np.full(14, np.nan)
    drive(qdot, 0.0, forces)
    expected = reference.step_values([qdot[dof] for dof in dofs], 0.0, 1e-3)
    np.testing.assert_array_equal(bits(forces[dofs]), bits(expected))
    np.testing.assert_array_equal(forces[:6], 0.0)
    with pytest.raises(InputError, match="torque"):
        compiled.command(np.zeros(3), 0.0)
    with pytest.raises(InputError, match="finite"):
        compiled.command([0.0] * 7 + [math.nan], 0.0)
    with pytest.raises(ValueError, match="qdot: must have shape"):
        drive(np.zeros(13), 0.0, forces)


@pytest.mark.parametrize("noise", [0.0, 3e-4])
def test_compiled_encoders_equal_the_reference_on_ties_zeros_and_non_finite_angles(noise):
    reference, compiled = Encoder(4096, 1e-3, noise), CompiledEncoder(4096, 1e-3, noise)
    rng = np.random.default_rng(5)
    dq = reference.resolution
    start = rng.normal(0.0, 3.0, 8)
    np.testing.assert_array_equal(
        bits(compiled.reset(start, seed=2)), bits(reference.reset(start, seed=2))
    )
    for k in range(2000):
        angles = rng.normal(0.0, 2.0, 8) * rng.choice([1e-6, 1.0, 1e3])
        angles[k % 8] = (rng.integers(-50, 50) + 0.5) * dq  # a tie: half to even
        angles[(k + 3) % 8] = [-0.0, 0.0, -0.4 * dq, 0.4 * dq, -1e-300][k % 5]
        if k % 13 == 0:
            angles[(k + 5) % 8] = [math.nan, math.inf, -math.inf][k % 3]
        positions = angles if k % 2 else angles.tolist()  # both accepted types
        with np.errstate(invalid="ignore"):
            expected, got = reference.sample(positions), compiled.sample(positions)
        for e, g in zip(expected, got, strict=True):
            np.testing.assert_array_equal(bits(g), bits(e), err_msg=f"sample {k}")
