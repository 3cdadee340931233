"""Computed-torque PD law (eq. 21-22)."""

import math

import numpy as np
import pytest

from allocator import ComputedTorqueLaw, Gains, InputError, Reference
from allocator.estimation.odometry import wrap_angle


@pytest.fixture(scope="module")
def law(vehicle):
    return ComputedTorqueLaw(
        vehicle, Gains(kp=(9.0, 9.0, 9.0), kd=(6.0, 6.0, 6.0)), friction_compensation=False
    )


def test_on_trajectory_the_law_is_pure_feedforward(vehicle, law, rng):
    """Zero error: F = A nudot_ff + B, with nudot_ff the reference acceleration in L."""
    for _ in range(20):
        pose = rng.uniform(-3, 3, 3)
        twist = rng.normal(size=3)
        steer = rng.uniform(-np.pi, np.pi, 4)
        psi = pose[2]
        rot = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
        accel_world = rng.normal(size=3)
        ref = Reference(pose.copy(), rot @ twist, accel_world)
        out = law.compute(ref, pose, twist, steer)
        # nudot = R^T (Xddot - Rdot nu): differentiate nu = R^T Xdot
        spin = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]]) * twist[2]
        expected_accel = rot.T @ (accel_world - rot @ spin @ twist)
        np.testing.assert_allclose(out.acceleration_body, expected_accel, atol=1e-12)
        inertia, bias = law.dynamics.compute(steer, twist)
        np.testing.assert_allclose(out.wrench, inertia @ expected_accel + bias, atol=1e-9)


def test_closed_loop_on_reduced_model_converges(vehicle, law):
    """Applying F to the model it linearizes gives e'' + K_D e' + K_P e = 0: from a
    0.1 m offset the error is critically damped (kp 9, kd 6): e(t) = e0 (1 + 3t) e^-3t."""
    dt, steps = 1e-3, 2000
    pose, twist = np.array([0.1, -0.1, 0.05]), np.zeros(3)
    steer = np.zeros(4)
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    for _ in range(steps):
        out = law.compute(ref, pose, twist, steer)
        inertia, bias = law.dynamics.compute(steer, twist)
        accel = np.linalg.solve(inertia, out.wrench - bias)
        # integrate in the world frame (semi-implicit Euler on the body twist)
        twist = twist + accel * dt
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pose = (
            pose
            + np.array([c * twist[0] - s * twist[1], s * twist[0] + c * twist[1], twist[2]]) * dt
        )
        steer = (
            np.arctan2(twist[1], twist[0]) * np.ones(4) if np.hypot(*twist[:2]) > 1e-6 else steer
        )
    t = steps * dt
    expected = 0.1 * (1 + 3 * t) * np.exp(-3 * t)
    assert abs(pose[0]) == pytest.approx(expected, rel=0.05)
    assert abs(pose[2]) == pytest.approx(0.5 * expected, rel=0.05)


def test_friction_compensation_is_joint_feedforward(vehicle):
    with_friction = ComputedTorqueLaw(vehicle)
    without = ComputedTorqueLaw(
        vehicle, friction_compensation=False, dynamics=with_friction.dynamics
    )
    steer, twist = np.zeros(4), np.array([0.2, 0.0, 0.0])
    rate = vehicle.jacobian(steer) @ twist
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    out = with_friction.compute(ref, np.zeros(3), twist, steer, rate)
    plain = without.compute(ref, np.zeros(3), twist, steer)
    np.testing.assert_allclose(out.feedforward, vehicle.friction_torque(rate))
    assert np.all(out.feedforward[0::2] > 0)  # rolling joints: compensated along the motion
    np.testing.assert_allclose(out.wrench, plain.wrench)  # F itself is eq. 22 without C^T M_f
    np.testing.assert_allclose(plain.feedforward, 0.0)


def test_heading_error_is_wrapped():
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(0.25) == pytest.approx(0.25)


def test_bad_input(vehicle, law):
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match="twist_body"):
        law.compute(ref, np.zeros(3), np.zeros(2), np.zeros(4))
    with pytest.raises(InputError, match="joint_rate"):
        ComputedTorqueLaw(vehicle, dynamics=law.dynamics).compute(
            ref, np.zeros(3), np.zeros(3), np.zeros(4)
        )
    with pytest.raises(InputError, match="kp"):
        Gains(kp=(1.0, np.inf, 1.0))


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_controller_switch_keeps_the_estimate(vehicle, backend):
    """A mode switch (as the service's mode queryable does) keeps the pose and the naive
    odometry, so the feedback does not jump; the numpy law keeps its dynamics model."""
    from allocator import Controller, UnknownSolverError

    controller = Controller(vehicle, mode="qp", backend=backend)
    ref = Reference(np.zeros(3), np.array([0.2, 0.0, 0.0]), np.zeros(3))
    steer = np.zeros(4)
    q = np.zeros(8)
    qdot = vehicle.jacobian(steer) @ np.array([0.2, 0.0, 0.0])
    for _ in range(200):
        q = q + qdot * 1e-3
        controller.step(q, qdot, 1e-3, ref)
    dynamics = controller.law.dynamics if backend == "numpy" else None
    controller.switch("naive", Gains(kp=(1.0, 1.0, 1.0), kd=(2.0, 2.0, 2.0)))
    out = controller.step(q + qdot * 1e-3, qdot, 1e-3, ref)
    assert out.pose[0] == pytest.approx(0.2 * 0.201, rel=1e-6)  # naive odometry kept running
    assert controller.allocator.mode == "pinv"
    if backend == "numpy":
        assert controller.law.dynamics is dynamics
        assert controller.law.gains.kp == (1.0, 1.0, 1.0)
    with pytest.raises(UnknownSolverError):
        controller.switch("qp", solver="nosuchsolver")
    assert controller.mode == "naive"  # nothing changed


@pytest.mark.parametrize("gains", [Gains(), Gains(kp=(100.0,) * 3, kd=(10.0,) * 3)])
@pytest.mark.parametrize("distance", [50.0, 1e300])
def test_regression_a_reference_50_m_away_commanded_more_than_the_speed_limit(
    vehicle, gains, distance
):
    """Issue 14: the PD error was unbounded, so a reference 50 m (or 1e300 m) away made
    the law drive the vehicle at 2.61 m/s (the motors' limit, not the 2 m/s of the
    trajectories). The position feedback's velocity K_D^-1 K_P e is now bounded: on
    the reduced model the vehicle approaches the far reference at MAX_COMMANDED_SPEED
    and no faster, in the reference's direction."""
    from allocator.control.law import MAX_COMMANDED_SPEED

    law = ComputedTorqueLaw(vehicle, gains, friction_compensation=False)
    ref = Reference(np.array([distance * 0.6, distance * 0.8, 0.0]), np.zeros(3), np.zeros(3))
    pose, twist, steer, dt = np.zeros(3), np.zeros(3), np.zeros(4), 1e-3
    speeds = []
    for _ in range(5000):
        out = law.compute(ref, pose, twist, steer)
        inertia, bias = law.dynamics.compute(steer, twist)
        twist = twist + np.linalg.solve(inertia, out.wrench - bias) * dt
        pose = pose + twist * dt  # heading stays 0: body frame = world frame
        speeds.append(float(np.hypot(*twist[:2])))
    assert max(speeds) <= MAX_COMMANDED_SPEED * (1 + 1e-9)
    assert speeds[-1] == pytest.approx(MAX_COMMANDED_SPEED, rel=1e-3)  # it does approach
    np.testing.assert_allclose(twist[:2] / speeds[-1], [0.6, 0.8], atol=1e-9)
    assert np.isfinite(out.pose_error).all() and out.pose_error[0] > 0  # reported unscaled


def test_the_feedback_bound_leaves_an_ordinary_error_alone(vehicle, law, monkeypatch):
    """Below the bound the law is eq. (21) as before, bit for bit (the same output
    with the bound removed)."""
    from allocator.control import law as law_module

    ref = Reference(np.array([0.05, -0.02, 0.01]), np.array([0.3, 0.1, 0.0]), np.zeros(3))
    args = (ref, np.zeros(3), np.array([0.25, 0.05, 0.0]), np.zeros(4))
    bounded = law.compute(*args)
    monkeypatch.setattr(law_module, "MAX_COMMANDED_SPEED", math.inf)
    monkeypatch.setattr(law_module, "MAX_COMMANDED_YAW_RATE", math.inf)
    unbounded = law.compute(*args)
    for mine, theirs in zip(bounded, unbounded, strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_feedback_scale_puts_the_commanded_velocity_on_the_bound():
    from allocator.control.law import feedback_scale

    assert feedback_scale((0.1, 0.0), (0.5, 0.0), 2.0) == 1.0
    assert feedback_scale((2.0, 0.0), (1.0, 1.0), 2.0) == 0.0  # the reference alone is at it
    s = feedback_scale((1.0, 0.0), (0.0, 10.0), 2.0)
    assert math.hypot(1.0, 10.0 * s) == pytest.approx(2.0)
    s = feedback_scale((0.0,), (-1e300,), 2.0)
    assert s * 1e300 == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(kp=(1e5, 4.0, 4.0)), "kp: gains must be <= 10000"),
        (dict(kp=(1e150, 4.0, 4.0)), "kp: gains must be <= 10000"),
        (dict(kd=(4.0, 101.0, 4.0)), "kd: gains must be <= 100"),
        (dict(kd=(4.0, 0.0, 4.0)), "kd: must be > 0 on every axis with kp > 0"),
    ],
)
def test_gains_out_of_their_range_are_rejected(kwargs, message):
    with pytest.raises(InputError, match=message):
        Gains(**kwargs)
    Gains(kp=(0.0, 4.0, 1e4), kd=(0.0, 100.0, 4.0))  # the bounds themselves, kp = kd = 0
