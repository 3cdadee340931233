"""Physics sanity of the DART plant: acceleration, sliding traction, back-EMF,
quantized encoders, watchdog, low-mu patch, kinematic consistency, determinism."""

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from allocator.errors import ConfigError, InputError, PlantError
from allocator.model.vehicle import load_vehicle
from pcv_sim.dart_plant import DartPlant
from pcv_sim.motor_driver import MotorDriverConfig
from pcv_sim.plant import PlantConfig
from pcv_sim.terrain import (
    MinFriction,
    PatchFriction,
    RandomWheelFriction,
    RectanglePatch,
    UniformFriction,
)

pytestmark = [pytest.mark.dart]

VEHICLE = load_vehicle(Path(__file__).parents[2] / "configs/vehicles/paper-4pcv.toml")
ROLL = slice(0, 8, 2)
STEER = slice(1, 8, 2)
IDEAL_DRIVER = MotorDriverConfig(
    current_time_constant=0.0,
    roll_no_load_speed=math.inf,
    steer_no_load_speed=math.inf,
    friction=False,
)


def roll_torque(value: float) -> np.ndarray:
    torque = np.zeros(8)
    torque[ROLL] = value
    return torque


def run(plant: DartPlant, torque, seconds: float):
    frame = None
    for _ in range(round(seconds / plant.config.control_period)):
        frame = plant.step(torque)
    return frame


def test_straight_acceleration_matches_mass_and_wheel_inertia():
    plant = DartPlant(VEHICLE, motor_driver=IDEAL_DRIVER, terrain=UniformFriction(1.0))
    plant.reset()
    tau = 2.0  # [N m] per rolling joint, casters aligned with +x
    run(plant, roll_torque(tau), 0.1)
    before = plant.truth()
    run(plant, roll_torque(tau), 0.3)
    after = plant.truth()
    r, wheel_spin = VEHICLE.wheel_radius, VEHICLE.inertias.wheel_moment[1]
    expected = 4 * tau / r / (VEHICLE.total_mass + 4 * wheel_spin / r**2)  # [m/s^2]
    measured = (after.twist[0] - before.twist[0]) / (after.stamp - before.stamp)
    assert measured == pytest.approx(expected, rel=1e-4)
    assert abs(after.twist[1]) < 1e-9 and abs(after.twist[2]) < 1e-9
    assert np.abs(after.contact_slip).max() < 1e-5  # rolling without slip


def test_sliding_traction_is_mu_times_normal_load():
    mu = 0.3
    plant = DartPlant(VEHICLE, motor_driver=IDEAL_DRIVER, terrain=UniformFriction(mu))
    plant.reset()
    run(plant, roll_torque(20.0), 0.05)  # 20 N m asks for 364 N per wheel; friction gives 169 N
    before = plant.truth()
    run(plant, roll_torque(20.0), 0.2)
    after = plant.truth()
    assert np.all(after.contact_slip[:, 0] < -0.5)  # all four contacts slide backwards
    traction = VEHICLE.total_mass * (after.twist[0] - before.twist[0]) / 0.2  # [N], all wheels
    assert traction / 4 == pytest.approx(mu * VEHICLE.normal_load_static[0], rel=1e-3)


def test_wheel_on_ice_spins_up_to_near_the_no_load_speed_and_no_further():
    no_load = 40.0  # [rad/s]
    driver = MotorDriverConfig(roll_no_load_speed=no_load)
    terrain = PatchFriction(1.0, [RectanglePatch.checked(0.0, 1.0, 0.0, 1.0, 0.01)])
    plant = DartPlant(VEHICLE, motor_driver=driver, terrain=terrain)
    plant.reset()
    torque = np.zeros(8)
    torque[0] = VEHICLE.torque_max[0]  # wheel 1 (at +x +y, on the ice patch), full torque
    rates = []
    for _ in range(1500):
        frame = plant.step(torque)
        rates.append(frame.rates[0])
    assert plant.wheel_mu[0] == 0.01
    settled = np.array(rates[-300:])
    # friction (0.02 qdot + 0.1) and traction (0.01 N r) hold it slightly below w0
    assert 0.9 * no_load < settled.min() and settled.max() < no_load
    assert frame.flags.back_emf_limited[0] and not frame.flags.back_emf_limited[1:].any()
    assert np.ptp(settled) < 0.05 * no_load  # bounded and steady, not growing


def test_encoder_frames_are_quantized_and_sequenced():
    plant = DartPlant(VEHICLE, PlantConfig(physics_dt=5e-4, control_period=2e-3))
    first = plant.reset(seed=1)
    assert first.seq == 0 and first.stamp == 0.0
    np.testing.assert_array_equal(first.rates, 0.0)
    np.testing.assert_array_equal(first.positions[ROLL], 0.0)
    quantum = 2 * math.pi / VEHICLE.counts_per_rev / 2e-3  # [rad/s] per count
    torque = roll_torque(3.0)
    torque[STEER] = 0.2
    for k in range(1, 101):
        frame = plant.step(torque)
        assert frame.seq == k and frame.stamp == pytest.approx(k * 2e-3, abs=1e-12)
        counts = frame.rates / quantum
        np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
    truth = plant.truth()
    np.testing.assert_allclose(
        frame.positions[STEER],
        truth.joint_positions[STEER],
        atol=math.pi / VEHICLE.counts_per_rev + 1e-12,
    )
    assert np.all(np.abs(frame.rates - truth.joint_rates) < 0.2)
    assert plant.observe() is frame


def test_watchdog_trips_when_commands_stop():
    plant = DartPlant(VEHICLE, motor_driver=MotorDriverConfig(watchdog_timeout=0.02))
    plant.reset()
    plant.step(roll_torque(1.0))
    assert not plant.step(None).flags.watchdog_tripped.any()  # holds the last command
    frames = [plant.step(None) for _ in range(60)]
    assert frames[-1].flags.watchdog_tripped.all()
    np.testing.assert_allclose(plant.driver.motor_torque, 0.0, atol=1e-12)  # lag decayed
    assert not plant.step(roll_torque(1.0)).flags.watchdog_tripped.any()


def test_low_mu_patch_makes_only_that_wheel_slip():
    wheel_1 = plant_wheel_xy()[0]
    patch = RectanglePatch.checked(
        wheel_1[0] - 0.1, wheel_1[0] + 2.0, wheel_1[1] - 0.1, wheel_1[1] + 0.1, 0.02
    )
    plant = DartPlant(VEHICLE, terrain=PatchFriction(1.0, [patch]))
    plant.reset()
    run(plant, roll_torque(5.0), 0.5)
    truth = plant.truth()
    np.testing.assert_array_equal(truth.mu, [0.02, 1.0, 1.0, 1.0])
    speed = np.hypot(truth.contact_slip[:, 0], truth.contact_slip[:, 1])
    assert speed[0] > 1.0  # [m/s] spinning on the patch
    assert np.all(speed[1:] < 0.01)


def plant_wheel_xy() -> np.ndarray:
    """(4, 2) contact points of the casters at the default spawn (phi = 0) [m]."""
    beta = np.asarray(VEHICLE.caster_angles)
    h, b = VEHICLE.caster_distance, VEHICLE.caster_offset
    return np.column_stack([h * np.cos(beta) - b, h * np.sin(beta)])


def test_pose_steering_and_kinematics_agree_with_the_allocator_model():
    steer = (0.3, -0.2, 0.5, 1.0)
    plant = DartPlant(VEHICLE, PlantConfig(initial_pose=(1.0, -2.0, 0.7), initial_steer=steer))
    frame = plant.reset()
    truth = plant.truth()
    np.testing.assert_allclose(truth.pose, [1.0, -2.0, 0.7], atol=1e-5)
    np.testing.assert_allclose(frame.positions[STEER], steer, atol=1e-4)
    wheel_centers = [
        plant.skeleton.getBodyNode(f"wheel_{i}").getWorldTransform().translation()
        for i in range(1, 5)
    ]
    np.testing.assert_allclose(truth.contact_points, np.array(wheel_centers)[:, :2], atol=1e-12)
    torque = roll_torque(1.5)
    torque[STEER] = [0.3, -0.3, 0.3, -0.3]
    run(plant, torque, 0.5)
    truth = plant.truth()
    slip = truth.contact_slip  # (4, 2) [m/s]
    assert np.abs(slip).max() < 1e-3  # mu 0.8 holds these torques (sub-mm/s creep only)
    # eq. (13) holds exactly once the contact's material velocity is accounted for:
    # rolling rate = c_roll nu - slip_long / r, steering rate = c_steer nu - slip_lat / b
    predicted = VEHICLE.jacobian(truth.joint_positions[STEER]) @ truth.twist
    predicted[ROLL] -= slip[:, 0] / VEHICLE.wheel_radius
    predicted[STEER] -= slip[:, 1] / VEHICLE.caster_offset
    np.testing.assert_allclose(truth.joint_rates, predicted, atol=1e-6)


def test_same_seed_bit_identical_different_seed_differs():
    def final_truth(seed: int):
        terrain = MinFriction(
            [UniformFriction(0.8), RandomWheelFriction(1, 0.02, 0.3, correlation_time=0.1)]
        )
        plant = DartPlant(
            VEHICLE, motor_driver=MotorDriverConfig(encoder_noise_std=1e-4), terrain=terrain
        )
        plant.reset(seed)
        torque = roll_torque(6.0)
        torque[STEER] = 0.5
        frame = run(plant, torque, 0.3)
        return plant.truth(), frame

    (a, frame_a), (b, frame_b), (c, _) = final_truth(3), final_truth(3), final_truth(4)
    for name in ("pose", "twist", "contact_slip", "mu", "joint_positions", "joint_rates"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(frame_a.rates, frame_b.rates)
    assert not np.array_equal(a.pose, c.pose)


def test_errors_are_typed_and_named():
    plant = DartPlant(VEHICLE)
    with pytest.raises(PlantError, match="reset"):
        plant.step(np.zeros(8))
    plant.reset()
    with pytest.raises(InputError, match="torque"):
        plant.step(np.zeros(3))
    plant.close()
    with pytest.raises(PlantError):
        plant.truth()
    with pytest.raises(InputError, match="control_period"):
        PlantConfig(physics_dt=1e-3, control_period=1.5e-3)
    with pytest.raises(ConfigError) as info:
        DartPlant.from_tables(VEHICLE, {"plant": {"settle_time": -1.0}})
    assert info.value.key == "plant.settle_time"
    with pytest.raises(ConfigError) as info:
        DartPlant.from_tables(VEHICLE, {"terrain": {"model": "uniform", "mu": "high"}})
    assert info.value.key == "terrain.mu"


def test_from_tables_reads_the_three_tables():
    plant = DartPlant.from_tables(
        VEHICLE,
        {
            "plant": {"control_period": 2e-3, "initial_pose": [0.5, 0.0, 0.0]},
            "motor_driver": {"roll_no_load_speed": 30.0},
            "terrain": {"model": "uniform", "mu": 0.5},
            "trajectory": {"ignored": True},
        },
    )
    assert plant.config.substeps == 2
    assert plant.driver.config.roll_no_load_speed == 30.0
    with plant:
        plant.reset()
        np.testing.assert_array_equal(plant.wheel_mu, 0.5)
        assert plant.truth().pose[0] == pytest.approx(0.5, abs=1e-6)


def test_the_documented_paper_config_builds_and_slips_wheel_1():
    text = (Path(__file__).parents[2] / "docs/plant.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, re.DOTALL).group(1)
    plant = DartPlant.from_tables(VEHICLE, tomllib.loads(block))
    plant.reset(seed=1)
    slip_speed, mu_1 = [], []
    for _ in range(40):  # 2 s
        run(plant, roll_torque(1.5), 0.05)
        truth = plant.truth()
        slip_speed.append(np.hypot(truth.contact_slip[:, 0], truth.contact_slip[:, 1]))
        mu_1.append(truth.mu[0])
        assert np.all(truth.mu[1:] == 0.8)
    slip_speed = np.array(slip_speed)
    assert min(mu_1) >= 0.01 and max(mu_1) <= 0.15
    assert slip_speed[:, 0].max() > 0.05  # [m/s] wheel 1 slips when mu_1 N r < 1.5 N m
    assert slip_speed[:, 1:].max() < 1e-3  # the others hold
