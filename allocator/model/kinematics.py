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
:mod:`allocator.model.kinematics_symbolic`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

N_CASTERS = 4
N_JOINTS = 8
JOINT_NAMES = tuple(f"{kind}_{i}" for i in range(1, N_CASTERS + 1) for kind in ("roll", "steer"))
ROLL = slice(0, N_JOINTS, 2)  # roll joints in the joint vector
STEER = slice(1, N_JOINTS, 2)  # steering joints in the joint vector
CASTER_OF_JOINT = np.repeat(np.arange(N_CASTERS), 2)  # (8,) caster index of each joint
# cos(phi - phase) gives (cos, sin) in row 0 and (-sin, cos) = d/dphi in row 1
_PHASE = np.array([[0.0, np.pi / 2], [-np.pi / 2, 0.0]])


class CasterKinematics:
    """Evaluates C(phi), dC/dphi and Cdot for fixed caster geometry.

    Each caster's two rows are ``K0_i + [cos phi_i, sin phi_i] @ K_i`` with fixed
    coefficient blocks; all four casters are one batched matmul.

    Args:
        wheel_radius: r [m].
        caster_offset: b [m].
        caster_distance: h [m].
        caster_angles: beta_i [rad], shape (4,).
    """

    def __init__(
        self,
        wheel_radius: float,
        caster_offset: float,
        caster_distance: float,
        caster_angles: NDArray[np.float64],
    ):
        r, b, h = wheel_radius, caster_offset, caster_distance
        beta = np.asarray(caster_angles, dtype=float)
        k0 = np.zeros((N_CASTERS, 2, 3))  # constant part of (roll row, steer row)
        kc = np.zeros((N_CASTERS, 2, 3))  # coefficient of cos(phi_i)
        ks = np.zeros((N_CASTERS, 2, 3))  # coefficient of sin(phi_i)
        for i, beta_i in enumerate(beta):
            kc[i, 0] = [1.0 / r, 0.0, -h * np.sin(beta_i) / r]
            ks[i, 0] = [0.0, 1.0 / r, h * np.cos(beta_i) / r]
            k0[i, 1] = [0.0, 0.0, -1.0]
            kc[i, 1] = [0.0, 1.0 / b, h * np.cos(beta_i) / b]
            ks[i, 1] = [-1.0 / b, 0.0, h * np.sin(beta_i) / b]
        self.constant = k0.reshape(N_CASTERS, 1, 6)  # (4, 1, 6)
        # (4, 2, 6): rows multiply (cos phi_i, sin phi_i); columns: (roll row, steer row)
        self.coefficients = np.stack([kc.reshape(N_CASTERS, 6), ks.reshape(N_CASTERS, 6)], axis=1)

    def jacobian(self, steer: NDArray[np.float64]) -> NDArray[np.float64]:
        """C(phi), shape (8, 3): joint rates [rad/s] per body twist (vx, vy, wz)."""
        trig = np.cos(steer[:, None, None] - _PHASE[:1])  # (4, 1, 2): cos, sin
        return (trig @ self.coefficients + self.constant).reshape(N_JOINTS, 3)

    def jacobian_and_dsteer(
        self, steer: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """C(phi) and the row-wise derivative dC/dphi, both (8, 3).

        Row j of dC/dphi is differentiated by its own caster's steering angle.
        """
        trig = np.cos(steer[:, None, None] - _PHASE)  # (4, 2, 2): (cos, sin), (-sin, cos)
        both = trig @ self.coefficients  # (4, 2, 6)
        return ((both[:, :1] + self.constant).reshape(N_JOINTS, 3), both[:, 1].reshape(N_JOINTS, 3))

    def jacobian_rate(
        self, steer: NDArray[np.float64], twist_body: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Cdot, shape (8, 3), along the motion ``phidot = C_steer(phi) nu``."""
        jac, djac = self.jacobian_and_dsteer(steer)
        steer_rate = jac[STEER] @ twist_body  # (4,) [rad/s]
        return djac * np.repeat(steer_rate, 2)[:, None]
