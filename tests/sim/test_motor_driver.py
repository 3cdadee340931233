"""Motor drivers and encoders, without DART: saturation, back-EMF, lag, friction,
watchdog, quantization, noise, config validation."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from allocator.errors import ConfigError, InputError
from allocator.model.vehicle import load_vehicle
from pcv_sim.encoder import Encoder
from pcv_sim.motor_driver import MotorDriver, MotorDriverConfig

VEHICLE = load_vehicle(Path(__file__).parents[2] / "configs/vehicles/paper-4pcv.toml")
DT = 1e-3  # [s]
STILL = np.zeros(8)


def ideal(**overrides) -> MotorDriver:
    """A driver with no lag, no back-EMF, no friction, unless overridden."""
    params = dict(
        current_time_constant=0.0,
        roll_no_load_speed=math.inf,
        steer_no_load_speed=math.inf,
        friction=False,
        watchdog_timeout=math.inf,
    )
    return MotorDriver(VEHICLE, MotorDriverConfig(**(params | overrides)))


def test_command_saturates_at_the_vehicle_limits():
    driver = ideal()
    command = np.array([50.0, -50.0, 3.0, -3.0, 20.0, -20.0, 0.0, 25.0])
    driver.command(command, 0.0)
    torque = driver.step(STILL, 0.0, DT)
    np.testing.assert_array_equal(torque, np.clip(command, -VEHICLE.torque_max, VEHICLE.torque_max))
    flags = driver.take_flags()
    np.testing.assert_array_equal(flags.saturated, [1, 1, 0, 0, 0, 0, 0, 1])
    assert not flags.back_emf_limited.any() and not flags.watchdog_tripped.any()


def test_back_emf_limits_torque_in_the_direction_of_motion_only():
    driver = ideal(roll_no_load_speed=40.0, steer_no_load_speed=10.0)
    tau_max = VEHICLE.torque_max
    driver.command(tau_max * np.array([1, 1, -1, -1, 1, 1, -1, -1]), 0.0)
    rates = np.array([10.0, 2.5, 10.0, 2.5, 60.0, 20.0, -30.0, -5.0])
    torque = driver.step(rates, 0.0, DT)
    expected = tau_max * np.array([0.75, 0.75, -1.0, -1.0, 0.0, 0.0, -0.25, -0.5])
    np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(driver.take_flags().back_emf_limited, [1, 1, 0, 0, 1, 1, 1, 1])
    assert not driver.take_flags().back_emf_limited.any()  # cleared once taken


def test_current_loop_step_response_has_the_time_constant():
    tau_c = 0.005  # [s]
    driver = ideal(current_time_constant=tau_c)
    driver.command(np.full(8, 10.0), 0.0)
    times = np.arange(1, 51) * DT
    response = np.array([driver.step(STILL, t - DT, DT)[0] for t in times])
    np.testing.assert_allclose(response, 10.0 * (1.0 - np.exp(-times / tau_c)), rtol=1e-12)
    assert response[4] == pytest.approx(10.0 * (1 - math.exp(-1)))  # 63 % after one tau


def test_friction_is_the_vehicles_drive_train_friction():
    driver = ideal(friction=True)
    driver.command(np.full(8, 5.0), 0.0)
    rates = np.linspace(-4.0, 4.0, 8)
    np.testing.assert_allclose(
        driver.step(rates, 0.0, DT), 5.0 - VEHICLE.friction_torque(rates), rtol=0, atol=1e-15
    )


def test_watchdog_zeroes_torque_after_silence_and_rearms():
    driver = ideal(watchdog_timeout=0.02)
    driver.command(np.full(8, 4.0), 0.0)
    torques = []
    for k in range(40):
        torques.append(driver.step(STILL, k * DT, DT)[0])
        if k == 20:
            assert not driver.take_flags().watchdog_tripped.any()
    assert torques[20] == 4.0 and torques[21] == 0.0  # silence > 20 ms from t = 21 ms on
    assert driver.take_flags().watchdog_tripped.all()
    driver.command(np.full(8, 2.0), 40 * DT)
    assert driver.step(STILL, 40 * DT, DT)[0] == 2.0
    assert not driver.take_flags().watchdog_tripped.any()


def test_command_rejects_bad_shapes_and_values():
    driver = ideal()
    with pytest.raises(InputError, match=r"torque: must have shape \(8,\)"):
        driver.command(np.zeros(7), 0.0)
    with pytest.raises(InputError, match="finite"):
        driver.command([0.0] * 7 + [math.nan], 0.0)


def test_encoder_rates_are_count_differences():
    period = 2e-3
    encoder = Encoder(4096, period)
    quantum = 2 * math.pi / 4096
    start = np.array([5.0, 0.3, 5.0, -0.3, 5.0, 1.0, 5.0, -1.0])
    encoder.reset(start)
    positions, rates = encoder.sample(start)
    np.testing.assert_array_equal(rates, 0.0)
    np.testing.assert_array_equal(positions[0::2], 0.0)  # rolling: relative to reset
    np.testing.assert_allclose(positions[1::2], start[1::2], atol=quantum / 2)  # steering: absolute
    rng = np.random.default_rng(0)
    for _ in range(20):
        true = start + rng.uniform(-0.05, 0.05, 8)
        positions, rates = encoder.sample(true)
        counts = rates / (quantum / period)
        np.testing.assert_allclose(counts, np.rint(counts), atol=1e-9)
        np.testing.assert_allclose(positions[1::2], true[1::2], atol=quantum / 2 + 1e-12)
        start = true


def test_encoder_noise_is_seeded_and_has_the_documented_spread():
    period, sigma = 1e-3, 2e-4
    samples = []
    for _ in range(2):
        encoder = Encoder(163840, period, noise_std=sigma)
        encoder.reset(STILL, seed=5)
        samples.append(np.array([encoder.sample(STILL)[1] for _ in range(2000)]))
    np.testing.assert_array_equal(samples[0], samples[1])
    quantum = 2 * math.pi / 163840
    expected = math.sqrt(2 * sigma**2 + quantum**2 / 6) / period
    assert encoder.rate_noise_std == pytest.approx(expected)
    assert samples[0].std() == pytest.approx(expected, rel=0.05)


def test_config_from_dict_defaults_and_errors():
    assert MotorDriverConfig.from_dict({}) == MotorDriverConfig()
    config = MotorDriverConfig.from_dict({"roll_no_load_speed": 30, "counts_per_rev": 4096})
    assert config.roll_no_load_speed == 30.0 and config.counts_per_rev == 4096
    assert MotorDriverConfig.from_dict(dataclasses.asdict(config)) == config
    for table, key in [
        ({"current_time_constant": -1.0}, "motor_driver.current_time_constant"),
        ({"roll_no_load_speed": 0.0}, "motor_driver.roll_no_load_speed"),
        ({"friction": 1}, "motor_driver.friction"),
        ({"counts_per_rev": 2.5}, "motor_driver.counts_per_rev"),
        ({"watchdog": 0.1}, "motor_driver.watchdog"),
    ]:
        with pytest.raises(ConfigError) as info:
            MotorDriverConfig.from_dict(table)
        assert info.value.key == key
