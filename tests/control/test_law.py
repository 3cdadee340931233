"""Computed-torque PD law (eq. 21-22)."""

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
