"""C(phi) against the contact-point geometry, the casadi derivation and finite differences."""

import numpy as np
import pytest

from allocator.model.kinematics import JOINT_NAMES
from allocator.model.kinematics_symbolic import derive_jacobian


def contact_points(vehicle, pose, steer):
    """(4, 2) world positions of the four contact points."""
    x, y, psi = pose
    rot = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    beta = np.array(vehicle.caster_angles)
    axes = vehicle.caster_distance * np.stack([np.cos(beta), np.sin(beta)], axis=1)
    heading = np.stack([np.cos(steer), np.sin(steer)], axis=1)
    return np.array([x, y]) + (axes - vehicle.caster_offset * heading) @ rot.T


def test_joint_order():
    assert JOINT_NAMES == (
        "roll_1",
        "steer_1",
        "roll_2",
        "steer_2",
        "roll_3",
        "steer_3",
        "roll_4",
        "steer_4",
    )


def test_jacobian_matches_contact_geometry(vehicle, rng):
    """Moving along qdot = C nu, every contact point rolls r*thetadot along its heading
    and has zero lateral velocity (central finite differences of its position)."""
    r, eps = vehicle.wheel_radius, 1e-6
    for _ in range(200):
        pose = rng.uniform([-1, -1, -np.pi], [1, 1, np.pi])
        steer = rng.uniform(-np.pi, np.pi, 4)
        twist = rng.normal(size=3) * [0.5, 0.5, 1.0]
        qdot = vehicle.jacobian(steer) @ twist
        steer_rate = qdot[1::2]
        psi = pose[2]
        rot = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
        pose_rate = rot @ twist
        forward = contact_points(vehicle, pose + eps * pose_rate, steer + eps * steer_rate)
        backward = contact_points(vehicle, pose - eps * pose_rate, steer - eps * steer_rate)
        velocity = (forward - backward) / (2 * eps)  # (4, 2) in W
        heading_world = psi + steer
        along = velocity[:, 0] * np.cos(heading_world) + velocity[:, 1] * np.sin(heading_world)
        lateral = -velocity[:, 0] * np.sin(heading_world) + velocity[:, 1] * np.cos(heading_world)
        np.testing.assert_allclose(along, r * qdot[0::2], atol=1e-7)
        np.testing.assert_allclose(lateral, 0.0, atol=1e-7)


def test_casadi_and_numpy_agree(vehicle, rng):
    sym_jac, sym_djac = derive_jacobian(
        vehicle.wheel_radius,
        vehicle.caster_offset,
        vehicle.caster_distance,
        np.array(vehicle.caster_angles),
    )
    for _ in range(100):
        steer = rng.uniform(-np.pi, np.pi, 4)
        psi = rng.uniform(-np.pi, np.pi)  # C must not depend on the heading
        jac, djac = vehicle.kinematics.jacobian_and_dsteer(steer)
        np.testing.assert_allclose(
            vehicle.jacobian(steer), np.array(sym_jac(steer, psi)), rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(jac, np.array(sym_jac(steer, psi)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(djac, np.array(sym_djac(steer, psi)), rtol=0, atol=1e-12)


def test_jacobian_rate_is_time_derivative(vehicle, rng):
    """Cdot from dC/dphi equals the finite difference of C along phidot = C_steer nu."""
    eps = 1e-6
    for _ in range(50):
        steer = rng.uniform(-np.pi, np.pi, 4)
        twist = rng.normal(size=3)
        steer_rate = vehicle.jacobian(steer)[1::2] @ twist
        numeric = (
            vehicle.jacobian(steer + eps * steer_rate) - vehicle.jacobian(steer - eps * steer_rate)
        ) / (2 * eps)
        np.testing.assert_allclose(
            vehicle.kinematics.jacobian_rate(steer, twist), numeric, atol=1e-6
        )


def test_paper_rows_at_zero_steer(vehicle):
    """Spot check against eq. (4)/(10): phi = 0 for caster 1 at beta = 45 deg."""
    r, b, h = vehicle.wheel_radius, vehicle.caster_offset, vehicle.caster_distance
    jac = vehicle.jacobian(np.zeros(4))
    beta = np.pi / 4
    np.testing.assert_allclose(jac[0], [1 / r, 0, h * np.sin(-beta) / r], atol=1e-12)
    np.testing.assert_allclose(jac[1], [0, 1 / b, (h * np.cos(-beta) - b) / b], atol=1e-12)


def test_jacobian_rejects_bad_steer(vehicle):
    from allocator import InputError

    with pytest.raises(InputError, match=r"steer: must have shape \(4,\)"):
        vehicle.jacobian(np.zeros(3))
    with pytest.raises(InputError, match="steer: must be finite"):
        vehicle.jacobian([0, 0, np.nan, 0])
