"""Tyre creep (pcv_sim/creep.py, docs/plant.md "Tyre creep"): with ``creep_compliance`` c > 0
every wheel's true contact slip is -c times the tangential force the ground gives it,
along and across the wheel, so it grows with the force; c = 0 (the default) is the
rigid contact, with no creep; both backends stay bit-identical; bad values are named
errors."""

import math
from pathlib import Path

import numpy as np
import pytest

from allocator.errors import ConfigError, InputError
from allocator.model.vehicle import load_vehicle
from pcv_sim.dart_plant import DartPlant
from pcv_sim.motor_driver import MotorDriverConfig
from pcv_sim.plant import PLANT_BACKENDS, PlantConfig
from pcv_sim.terrain import UniformFriction

pytestmark = [pytest.mark.dart]

VEHICLE = load_vehicle(Path(__file__).parents[2] / "configs/vehicles/paper-4pcv.toml")
IDEAL_DRIVER = MotorDriverConfig(
    current_time_constant=0.0,
    roll_no_load_speed=math.inf,
    steer_no_load_speed=math.inf,
    friction=False,
)
CREEP = 3.5e-5  # [(m/s)/N], configs/scenarios/creep-tyres.toml's


def creeping_plant(compliance: float, backend: str = "compiled") -> DartPlant:
    plant = DartPlant(
        VEHICLE,
        PlantConfig(creep_compliance=compliance),
        motor_driver=IDEAL_DRIVER,
        terrain=UniformFriction(1.0),
        backend=backend,
    )
    plant.reset()
    return plant


def roll_torque(value: float) -> np.ndarray:
    torque = np.zeros(8)
    torque[0::2] = value
    return torque


def run(plant: DartPlant, torque: np.ndarray, periods: int) -> None:
    for _ in range(periods):
        plant.step(torque)


def ground_forces_on_wheels(plant: DartPlant) -> np.ndarray:
    """(4, 2) the tangential force of the ground on each wheel in the last physics step
    [N], (longitudinal, lateral) along the caster heading, from DART's contacts."""
    truth = plant.truth()
    result = plant._world.getLastCollisionResult()
    forces = np.full((4, 2), np.nan)
    for k in range(result.getNumContacts()):
        contact = result.getContact(k)
        first = contact.collisionObject1.getShapeFrame().asShapeNode().getBodyNodePtr()
        second = contact.collisionObject2.getShapeFrame().asShapeNode().getBodyNodePtr()
        force = np.asarray(contact.force)  # on the first body, in W
        wheel = first.getName()
        if not wheel.startswith("wheel_"):
            wheel, force = second.getName(), -force
        i = int(wheel.removeprefix("wheel_")) - 1
        heading = truth.pose[2] + truth.joint_positions[2 * i + 1]
        cos, sin = math.cos(heading), math.sin(heading)
        forces[i] = cos * force[0] + sin * force[1], -sin * force[0] + cos * force[1]
    return forces


def test_a_driven_wheel_creeps_at_the_compliance_times_its_traction_and_not_without_creep():
    r, wheel_spin = VEHICLE.wheel_radius, VEHICLE.inertias.wheel_moment[1]
    creep, traction = [], []
    for tau in (0.5, 1.0, 2.0):  # [N m] per rolling joint, casters along +x
        for compliance in (CREEP, 0.0):
            plant = creeping_plant(compliance)
            run(plant, roll_torque(tau), 300)
            before = plant.truth()
            run(plant, roll_torque(tau), 100)
            after = plant.truth()
            acceleration = (after.twist[0] - before.twist[0]) / (after.stamp - before.stamp)
            if compliance == 0.0:
                assert np.abs(after.contact_slip).max() < 1e-5  # rigid: rolling, no creep
                continue
            force = (tau - wheel_spin * acceleration / r) / r  # [N] ground on each wheel
            # the rim runs ahead of the ground: slip = -c F, steady, along the wheel only
            np.testing.assert_allclose(after.contact_slip[:, 0], -CREEP * force, rtol=1e-3)
            np.testing.assert_allclose(
                after.contact_slip[:, 0], before.contact_slip[:, 0], rtol=1e-3
            )
            assert np.abs(after.contact_slip[:, 1]).max() < 1e-9
            creep.append(-after.contact_slip[0, 0])
            traction.append(force)
    assert np.all(np.diff(creep) > 0) and np.all(np.diff(traction) > 0)  # grows with F


def test_creep_is_the_same_law_along_and_across_every_wheel():
    torque = np.zeros(8)
    torque[0::2] = (1.0, 0.5, -0.3, 0.8)  # rolling [N m]
    torque[1::2] = (0.3, -0.2, 0.1, 0.25)  # steering [N m]: lateral contact forces
    plant = creeping_plant(CREEP)
    run(plant, torque, 20)  # the creep settles in a few physics steps (pcv_sim.creep)
    for _ in range(4):  # up to 60 ms, while the casters are still near phi = 0
        run(plant, torque, 10)
        forces = ground_forces_on_wheels(plant)
        slip = plant.truth().contact_slip
        assert np.abs(forces[:, 1]).min() > 3.0  # [N] every wheel pushed sideways too
        np.testing.assert_allclose(slip, -CREEP * forces, rtol=0.02, atol=5e-6)


def test_both_backends_stay_bit_identical_with_creep():
    torque = np.zeros(8)
    torque[0::2], torque[1::2] = 1.0, 0.2
    streams = {}
    for backend in PLANT_BACKENDS:
        plant = creeping_plant(CREEP, backend)
        values = []
        for _ in range(100):
            frame = plant.step(torque)
            truth = plant.truth()
            values += [frame.positions, frame.rates, truth.pose, truth.twist, truth.contact_slip]
        streams[backend] = np.concatenate([np.ravel(v) for v in values])
    python, compiled = streams["python"], streams["compiled"]
    np.testing.assert_array_equal(python.view(np.uint64), compiled.view(np.uint64))
    assert np.abs(python).max() > 0.0


@pytest.mark.parametrize("value", [-1e-5, math.nan, math.inf, "soft"])
def test_a_bad_creep_compliance_is_a_named_error(value):
    with pytest.raises(InputError, match="creep_compliance") as info:
        PlantConfig(creep_compliance=value)
    assert info.value.argument == "creep_compliance"
    with pytest.raises(ConfigError) as error:
        DartPlant.from_tables(VEHICLE, {"plant": {"creep_compliance": value}})
    assert error.value.key == "plant.creep_compliance"
    assert "creep_compliance" in str(error.value) and "\n" not in str(error.value)


def test_the_default_is_rigid_contact_on_one_fixed_ground():
    assert PlantConfig().creep_compliance == 0.0
    plant = creeping_plant(0.0)
    names = [plant._world.getSkeleton(k).getName() for k in range(plant._world.getNumSkeletons())]
    assert names[1:] == ["ground"]
    plant = creeping_plant(CREEP)
    names = [plant._world.getSkeleton(k).getName() for k in range(plant._world.getNumSkeletons())]
    assert names[1:] == [f"creep_pad_{i}" for i in range(1, 5)]
