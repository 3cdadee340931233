"""Caster kinematics: joint rates from the body twist, ``qdot = C(phi) nu`` (eq. 13).

Joint order everywhere: ``[roll_1, steer_1, ..., roll_4, steer_4]``; body twist
``nu = (vx, vy, wz)`` in the body frame L [m/s, m/s, rad/s]. For caster i with
steering axis at ``h (cos beta_i, sin beta_i)`` in L, steering angle ``phi_i``
relative to L and the contact trailing the axis by ``b`` along the heading:

.. math::

    c_{roll,i}  &= \\tfrac{1}{r} [\\cos\\phi_i,\\ \\sin\\phi_i,\\ h \\sin(\\phi_i - \\beta_i)] \\\\
    c_{steer,i} &= \\tfrac{1}{b} [-\\sin\\phi_i,\\ \\cos\\phi_i,\\ h \\cos(\\phi_i - \\beta_i) - b]

(no slip along the heading; zero lateral velocity of the trailing contact).
This is ``J = J_h^{-1} J_A`` of eq. (10). Every entry is affine in
``cos phi`` and ``sin phi``, so C is evaluated as a fixed template
``K0 + Kc cos(phi) + Ks sin(phi)``: the derivation is checked symbolically in
:mod:`allocator.kinematics_symbolic`.
"""

from __future__ import annotations

import numpy as np

N_CASTERS = 4
N_JOINTS = 8
JOINT_NAMES = tuple(f"{kind}_{i}" for i in range(1, N_CASTERS + 1) for kind in ("roll", "steer"))
ROLL = slice(0, N_JOINTS, 2)   # roll joints in the joint vector
STEER = slice(1, N_JOINTS, 2)  # steering joints in the joint vector
CASTER_OF_JOINT = np.repeat(np.arange(N_CASTERS), 2)  # (8,) caster index of each joint


class CasterKinematics:
    """Evaluates C(phi), dC/dphi and Cdot for fixed caster geometry.

    Args:
        wheel_radius: r [m].
        caster_offset: b [m].
        caster_distance: h [m].
        caster_angles: beta_i [rad], shape (4,).
    """

    def __init__(self, wheel_radius: float, caster_offset: float, caster_distance: float,
                 caster_angles: np.ndarray):
        r, b, h = wheel_radius, caster_offset, caster_distance
        beta = np.asarray(caster_angles, dtype=float)
        self.k0 = np.zeros((N_JOINTS, 3))  # (8, 3) constant part
        self.kc = np.zeros((N_JOINTS, 3))  # (8, 3) coefficient of cos(phi)
        self.ks = np.zeros((N_JOINTS, 3))  # (8, 3) coefficient of sin(phi)
        for i, beta_i in enumerate(beta):
            roll, steer = 2 * i, 2 * i + 1
            self.kc[roll] = [1.0 / r, 0.0, -h * np.sin(beta_i) / r]
            self.ks[roll] = [0.0, 1.0 / r, h * np.cos(beta_i) / r]
            self.k0[steer] = [0.0, 0.0, -1.0]
            self.kc[steer] = [0.0, 1.0 / b, h * np.cos(beta_i) / b]
            self.ks[steer] = [-1.0 / b, 0.0, h * np.sin(beta_i) / b]

    def jacobian(self, steer: np.ndarray) -> np.ndarray:
        """C(phi), shape (8, 3): joint rates [rad/s] per body twist (vx, vy, wz)."""
        cos = np.cos(steer)[CASTER_OF_JOINT, None]
        sin = np.sin(steer)[CASTER_OF_JOINT, None]
        return self.k0 + self.kc * cos + self.ks * sin

    def jacobian_dsteer(self, steer: np.ndarray) -> np.ndarray:
        """Row-wise derivative dC/dphi, shape (8, 3): row j by its own caster's phi."""
        cos = np.cos(steer)[CASTER_OF_JOINT, None]
        sin = np.sin(steer)[CASTER_OF_JOINT, None]
        return self.ks * cos - self.kc * sin

    def jacobian_rate(self, steer: np.ndarray, twist_body: np.ndarray) -> np.ndarray:
        """Cdot, shape (8, 3), along the motion ``phidot = C_steer(phi) nu``."""
        cos = np.cos(steer)[CASTER_OF_JOINT, None]
        sin = np.sin(steer)[CASTER_OF_JOINT, None]
        jac = self.k0 + self.kc * cos + self.ks * sin
        steer_rate = jac[STEER] @ twist_body  # (4,) [rad/s]
        return (self.ks * cos - self.kc * sin) * steer_rate[CASTER_OF_JOINT, None]
