"""The per-wheel friction estimate (allocator/estimation/friction.py, issue 13 item 2):
its parts on synthetic data (the momentum observer, the normal loads, the update rules,
the settings); the whole on plants with known per-wheel mu is
tests/sim/test_friction_plants.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from allocator import InputError
from allocator.config import Table
from allocator.control.settings import controller_settings_from_table
from allocator.estimation.friction import (
    MIN_LOAD_FRACTION,
    FrictionConfig,
    FrictionEstimator,
    joint_inertias,
)
from allocator.model.kinematics import ROLL, STEER

DT = 1e-3  # [s]


def test_the_centre_of_mass_height_is_the_urdf_bodies(vehicle):
    """Chassis 214 kg at r + drop + H/2 = 0.21 m, links at 0.095 m, wheels at 0.055 m."""
    expected = (214.0 * 0.21 + 6.0 * 0.095 + 10.0 * 0.055) / 230.0
    assert vehicle.com_height == pytest.approx(expected, rel=1e-12)


def _drive(estimator, vehicle, external, steps, rng=None):
    """Integrate each joint's ``D qddot = tau - M_f(qdot) - external`` with a sinusoidal
    command and feed the estimator the rates; returns its last estimate."""
    inertia = joint_inertias(vehicle)
    qdot = np.zeros(8)
    steer, jac = np.zeros(4), vehicle.jacobian(np.zeros(4))
    twist, none = np.zeros(3), np.zeros(8)
    out = None
    for k in range(steps):
        command = 2.0 * np.sin(2 * np.pi * k * DT * np.arange(1, 9) / 4)
        out = estimator.update(qdot, steer, jac, twist, none, none, np.ones(8, bool), DT)
        estimator.command(command)
        drive = command - vehicle.friction_torque(qdot) - external
        qdot = qdot + drive / inertia * DT
    return out


def test_the_observer_recovers_the_torque_the_ground_takes(vehicle):
    """With joints driven by a varying command against a constant external torque, the
    observer's contact forces converge to external / (r, b) (eq. 8): the wheel inertia
    and the drive-train friction are accounted for."""
    external = np.array([1.0, 0.2, -0.5, 0.1, 2.0, -0.3, 0.0, 0.05])  # [N m]
    estimate = _drive(FrictionEstimator(vehicle), vehicle, external, 2000)
    arm = np.where(np.arange(8) % 2 == 0, vehicle.wheel_radius, vehicle.caster_offset)
    np.testing.assert_allclose(estimate.contact_force.ravel(), external / arm, rtol=1e-3, atol=1e-3)


def test_normal_loads_carry_the_weight_and_the_load_transfer(vehicle):
    estimator = FrictionEstimator(vehicle)
    weight = vehicle.total_mass * vehicle.gravity
    at_rest = estimator.normal_loads(np.zeros(4), np.zeros(2))
    assert at_rest.sum() == pytest.approx(weight)
    # casters trailing behind (heading +x): the front contacts are nearer the centre
    front = np.cos(np.asarray(vehicle.caster_angles)) > 0
    assert np.all(at_rest[front] > at_rest[~front])
    steer = np.array([0.3, -1.0, 2.0, 0.5])
    accel = np.array([1.0, -0.5])
    loads = estimator.normal_loads(steer, accel)
    x = estimator.axis[:, 0] - vehicle.caster_offset * np.cos(steer)
    y = estimator.axis[:, 1] - vehicle.caster_offset * np.sin(steer)
    tilt = -vehicle.total_mass * vehicle.com_height
    assert loads.sum() == pytest.approx(weight)
    assert loads @ x == pytest.approx(tilt * accel[0])
    assert loads @ y == pytest.approx(tilt * accel[1])
    lifted = estimator.normal_loads(np.zeros(4), np.array([50.0, 0.0]))
    assert lifted.min() == pytest.approx(MIN_LOAD_FRACTION * vehicle.normal_load_static[0])


def _update(estimator, vehicle, measured_force, slipping_wheel=None, dt=DT):
    """One update in which the observer already holds ``measured_force`` [N] on every
    wheel's rolling joint and, if given, that wheel slips (outside the subset, spinning
    up in the direction of its force)."""
    external = np.zeros(8)
    external[ROLL] = measured_force * vehicle.wheel_radius
    estimator._started = True  # the observer at rest, holding r = external
    estimator._momentum0 = np.zeros(8)
    estimator._external = external
    estimator._integral = external / estimator.config.observer_bandwidth
    estimator._command = external.copy()  # keeps it: no change of momentum
    subset, slip = np.ones(8, bool), np.zeros(8)
    if slipping_wheel is not None:
        subset[2 * slipping_wheel] = False
        slip[2 * slipping_wheel] = 0.5
    rates = np.zeros(8)
    estimator._rate_prev = rates
    return estimator.update(
        rates, np.zeros(4), vehicle.jacobian(np.zeros(4)), np.zeros(3), rates, slip, subset, dt
    )


def test_slip_measures_grip_bounds_and_no_evidence_relaxes(vehicle):
    config = FrictionConfig(hold_time=0.5, recovery_time=1.0, slip_time_constant=0.01)
    estimator = FrictionEstimator(vehicle, config)
    load = estimator.normal_loads(np.zeros(4), np.zeros(2))[0]
    # slipping wheel 0 at 0.2 mu N: the estimate follows it within a few time constants
    for _ in range(100):
        estimate = _update(estimator, vehicle, 0.2 * load, slipping_wheel=0)
    assert estimate.slipping.tolist() == [True, False, False, False]
    assert 0.1 < estimate.measured[0] < 0.4  # |f| / N, N with the load transfer
    assert estimate.mu[0] == pytest.approx(estimate.measured[0], rel=1e-3)
    assert estimate.mu[1:] == pytest.approx(vehicle.mu)  # the others: the nominal
    # gripping: |f| / N is a lower bound, taken at once; within the hold it stays
    gripping = _update(estimator, vehicle, 0.3 * load)
    bound = gripping.mu[0]
    assert bound == gripping.measured[0] > estimate.mu[0]
    estimate = _update(estimator, vehicle, 0.1 * load, dt=0.4)
    assert estimate.mu[0] == bound
    # past the hold: relaxes toward the nominal with the recovery time
    estimate = _update(estimator, vehicle, 0.1 * load, dt=0.2)
    relax = -math.expm1(-0.2 / config.recovery_time)
    assert estimate.mu[0] == pytest.approx(bound + relax * (vehicle.mu - bound), rel=1e-12)
    # the configured mu is the upper end
    estimate = _update(estimator, vehicle, 2.0 * load)
    assert estimate.mu.max() == vehicle.mu


def test_an_excluded_wheel_that_does_not_dissipate_is_not_slipping(vehicle):
    """The subset choice can swap a slipping pair of wheels for a gripping one; a wheel
    whose excess rate takes power from its contact (force and excess rate of opposite
    signs) is not sliding, and its force is not taken as mu N."""
    estimator = FrictionEstimator(vehicle)
    load = estimator.normal_loads(np.zeros(4), np.zeros(2))[0]
    estimate = _update(estimator, vehicle, -0.2 * load, slipping_wheel=0)  # force < 0, slip > 0
    assert not estimate.slipping.any()
    assert estimate.mu[0] == vehicle.mu


def test_the_pyramid_loads_scale_the_bound_to_the_estimate(vehicle):
    estimator = FrictionEstimator(vehicle, FrictionConfig(margin=0.25))
    estimate = _update(estimator, vehicle, 0.0)
    loads = estimator.pyramid_loads(estimate._replace(mu=np.array([0.8, 0.4, 0.1, 0.05])), 0.8)
    np.testing.assert_allclose(
        0.8 * loads, 0.75 * np.array([0.8, 0.4, 0.1, 0.05]) * estimate.normal_load
    )


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("margin", 1.0),
        ("margin", -0.1),
        ("observer_bandwidth", 0.0),
        ("slip_time_constant", -1.0),
        ("recovery_time", math.inf),
        ("mu_floor", 2.0),
        ("use_in_qp", "yes"),
        ("distrust_below", -0.1),
        ("distrust_below", 1.5),
        ("distrust_others", 0.0),
        ("distrust_others", 1.5),
    ],
)
def test_bad_settings_name_the_key(key, value):
    with pytest.raises(InputError, match=key):
        FrictionConfig(**{key: value})
    table = Table({"friction": {key: value}}, "exp.toml", "controller.")
    with pytest.raises(Exception, match=f"controller.friction.{key}"):
        controller_settings_from_table(table)


@pytest.mark.parametrize(
    ("mu", "expected"),
    [
        ([0.1, 0.8, 0.6, 0.4], [True, False, False, False]),  # one wheel stands out
        ([0.8, 0.8, 0.19, 0.8], [False, False, True, False]),
        ([0.1, 0.3, 0.8, 0.8], [False] * 4),  # another wheel low too: spread
        ([0.1, 0.1, 0.8, 0.8], [False] * 4),  # two wheels on ice
        ([0.2, 0.8, 0.8, 0.8], [False] * 4),  # at the threshold: not below it
        ([0.8, 0.8, 0.8, 0.8], [False] * 4),
    ],
)
def test_the_wheel_whose_estimate_stands_out_low_is_distrusted(vehicle, mu, expected):
    """eq. N8 with ``distrust_below`` 0.25 and ``distrust_others`` 0.5 of mu 0.8."""
    config = FrictionConfig(distrust_below=0.25, distrust_others=0.5)
    estimator = FrictionEstimator(vehicle, config, mu_nominal=0.8)
    assert estimator.distrusted(np.array(mu)).tolist() == expected
    default = FrictionEstimator(vehicle, FrictionConfig(), mu_nominal=0.8)
    assert default.distrusted(np.array(mu)).tolist() == expected
    off = FrictionEstimator(vehicle, FrictionConfig(distrust_below=0.0), mu_nominal=0.8)
    assert not off.distrusted(np.array(mu)).any()


def test_the_estimate_names_the_distrusted_wheel(vehicle):
    """After wheel 3 slipped on mu 0.05 the update's ``distrusted`` names it (and only
    with the distrust on)."""
    for below, expected in ((0.25, [False, False, True, False]), (0.0, [False] * 4)):
        estimator = FrictionEstimator(vehicle, FrictionConfig(distrust_below=below))
        load = vehicle.normal_load_static[2]
        for _ in range(200):
            estimate = _update(estimator, vehicle, 0.05 * load, slipping_wheel=2)
        assert estimate.mu[2] < 0.25 * estimator.mu_nominal
        assert estimate.distrusted.tolist() == expected


def test_the_controller_table_sets_it():
    table = Table({"friction": {"use_in_qp": True, "margin": 0.1}}, "exp.toml", "controller.")
    settings = controller_settings_from_table(table)
    assert settings.friction == FrictionConfig(use_in_qp=True, margin=0.1)
    assert controller_settings_from_table(Table({}, "exp.toml", "controller.")).friction == (
        FrictionConfig()
    )


def test_steering_inertia_counts_the_trails(vehicle):
    inertia = joint_inertias(vehicle)
    assert inertia[ROLL] == pytest.approx(0.5 * vehicle.wheel_mass * vehicle.wheel_radius**2)
    assert np.all(inertia[STEER] > vehicle.inertias.wheel_moment[2])
