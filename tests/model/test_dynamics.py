"""Reduced dynamics A, B (eq. 12) from pinocchio against independent checks."""

import numpy as np
import pinocchio as pin
import pytest

from allocator.model.dynamics import ReducedDynamics


@pytest.fixture(scope="module")
def dynamics(vehicle):
    return ReducedDynamics(vehicle)


def test_inertia_matches_analytic_formula_for_massless_casters(vehicle, rng):
    """design.md: A = diag(m, m, I_p) + sum_i I_w c_r c_r^T + J_c (c_s + e3)(c_s + e3)^T."""
    model = ReducedDynamics(vehicle, massless_casters=True)
    inertias = vehicle.inertias
    spin = inertias.wheel_moment[1]
    vertical = inertias.wheel_moment[2] + inertias.steer_link_moment[2]
    e3 = np.array([0.0, 0.0, 1.0])
    for _ in range(100):
        steer = rng.uniform(-np.pi, np.pi, 4)
        jac = vehicle.jacobian(steer)
        expected = np.diag([vehicle.total_mass, vehicle.total_mass, inertias.chassis_moment[2]])
        for i in range(4):
            roll, turn = jac[2 * i], jac[2 * i + 1] + e3
            expected += spin * np.outer(roll, roll) + vertical * np.outer(turn, turn)
        inertia, _ = model.compute(steer, rng.normal(size=3))
        np.testing.assert_allclose(inertia, expected, rtol=1e-12, atol=1e-10)


def test_inertia_is_symmetric_positive_definite(dynamics, rng):
    for _ in range(50):
        inertia, _ = dynamics.compute(rng.uniform(-np.pi, np.pi, 4), rng.normal(size=3))
        np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
        assert np.linalg.eigvalsh(inertia).min() > 0


def constrained_acceleration(vehicle, dynamics, steer, twist, torques, eps=1e-6):
    """nudot from the joint-space equations with the rolling constraints as Lagrange
    multipliers (KKT), the constraint derivative taken by finite differences:

        M vdot + h = S^T tau + G^T lambda,   G vdot + Gdot v = 0,   G = [-C, I] (permuted)
    """
    model, data = dynamics.model, dynamics.data
    nv = model.nv

    def constraint(phi):
        G = np.zeros((8, nv))
        G[:, :3] = -vehicle.jacobian(phi)
        G[np.arange(8), dynamics.v_index] = 1.0
        return G

    q = dynamics.configuration(steer)
    v = dynamics.joint_velocity(steer, twist)
    steer_rate = v[dynamics.v_index][1::2]
    G = constraint(steer)
    G_rate = (constraint(steer + eps * steer_rate) - constraint(steer - eps * steer_rate)) / (
        2 * eps
    )
    mass = dynamics.mass_matrix(steer)
    bias = pin.rnea(model, data, q, v, np.zeros(nv))  # h(q, v), gravity off
    force = np.zeros(nv)
    force[dynamics.v_index] = torques
    kkt = np.block([[mass, G.T], [G, np.zeros((8, 8))]])
    rhs = np.concatenate([force - bias, -G_rate @ v])
    return np.linalg.solve(kkt, rhs)[:3]


@pytest.mark.parametrize("massless", [False, True])
def test_bias_matches_constrained_multibody_dynamics(vehicle, rng, massless):
    """A nudot + B = C^T tau reproduces the KKT-constrained multibody acceleration."""
    dynamics = ReducedDynamics(vehicle, massless_casters=massless)
    for _ in range(30):
        steer = rng.uniform(-np.pi, np.pi, 4)
        twist = rng.normal(size=3) * [0.5, 0.5, 1.0]
        torques = rng.normal(size=8)
        inertia, bias = dynamics.compute(steer, twist)
        reduced = np.linalg.solve(inertia, vehicle.jacobian(steer).T @ torques - bias)
        expected = constrained_acceleration(vehicle, dynamics, steer, twist, torques)
        np.testing.assert_allclose(reduced, expected, rtol=1e-6, atol=1e-7)


def test_bias_is_quadratic_in_twist(dynamics, rng):
    steer = rng.uniform(-np.pi, np.pi, 4)
    twist = rng.normal(size=3)
    _, bias = dynamics.compute(steer, twist)
    _, bias_double = dynamics.compute(steer, 2 * twist)
    _, bias_zero = dynamics.compute(steer, np.zeros(3))
    np.testing.assert_allclose(bias_double, 4 * bias, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bias_zero, 0.0, atol=1e-12)
    assert np.linalg.norm(bias) > 0  # the casters' inertia does couple


def test_friction_torque_opposes_motion(vehicle, rng):
    rate = rng.normal(size=8) * 5
    friction = vehicle.friction_torque(rate)
    assert np.all(friction * rate > 0)  # M_f has the sign of qdot: it is subtracted from tau
    np.testing.assert_allclose(vehicle.friction_torque(np.zeros(8)), 0.0)
