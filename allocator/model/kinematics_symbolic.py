"""Symbolic derivation of C(phi) and dC/dphi from the contact-point geometry (casadi).

Used to derive and check the numpy template of :mod:`allocator.model.kinematics`; it is
not on the control path (a casadi call costs 5-9x the numpy template).

Derivation: the contact point of caster i in the world frame is

.. math::

    p_i = [x, y] + R(\\psi) \\left(h [\\cos\\beta_i, \\sin\\beta_i]
          - b [\\cos\\phi_i, \\sin\\phi_i]\\right)

With the heading ``e_i = R(psi) [cos phi_i, sin phi_i]`` and its normal ``n_i``
in the world, rolling without slip and no lateral slip of the contact read

.. math::  e_i^T \\dot p_i = r \\dot\\theta_i, \\qquad n_i^T \\dot p_i = 0,

where ``dp_i/dt`` is linear in ``Xdot = R(psi) nu`` and ``phidot_i``. Solving
for ``(thetadot_i, phidot_i)`` and differentiating with respect to ``nu`` gives
the rows of C; casadi's Jacobian of C with respect to phi gives dC/dphi.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from allocator.extras import needs_extra

with needs_extra("test", "allocator.model.kinematics_symbolic (casadi)"):
    import casadi as ca


def derive_jacobian(
    wheel_radius: float,
    caster_offset: float,
    caster_distance: float,
    caster_angles: NDArray[np.float64],
) -> tuple[ca.Function, ca.Function]:
    """Return casadi Functions ``C(phi, psi) -> (8, 3)`` and ``dC(phi, psi) -> (8, 3)``.

    ``psi`` (the heading) is an input so that a test can show C does not depend
    on it. ``dC`` is row-wise: row j differentiated by its own caster's angle.
    """
    r, b, h = wheel_radius, caster_offset, caster_distance
    phi = ca.SX.sym("phi", 4)
    nu = ca.SX.sym("nu", 3)
    pose = ca.SX.sym("pose", 3)  # (x, y, psi) in W
    psi = pose[2]
    rot = ca.vertcat(ca.horzcat(ca.cos(psi), -ca.sin(psi)), ca.horzcat(ca.sin(psi), ca.cos(psi)))
    pose_rate = ca.vertcat(rot @ nu[:2], nu[2])  # Xdot in W
    steer_rate = ca.SX.sym("phidot")
    rows = []
    for i, beta in enumerate(np.asarray(caster_angles, dtype=float)):
        axis = h * ca.vertcat(np.cos(beta), np.sin(beta))
        heading_body = ca.vertcat(ca.cos(phi[i]), ca.sin(phi[i]))
        contact = pose[:2] + rot @ (axis - b * heading_body)
        contact_rate = (
            ca.jacobian(contact, pose) @ pose_rate + ca.jacobian(contact, phi[i]) * steer_rate
        )
        heading = rot @ heading_body
        normal = rot @ ca.vertcat(-ca.sin(phi[i]), ca.cos(phi[i]))
        # n^T pdot = 0 is affine in phidot: a0 + a1 phidot = 0.
        lateral = ca.dot(normal, contact_rate)
        a1 = ca.jacobian(lateral, steer_rate)
        a0 = ca.substitute(lateral, steer_rate, 0)
        steer_rate_solution = -a0 / a1
        roll_rate = (
            ca.substitute(ca.dot(heading, contact_rate), steer_rate, steer_rate_solution) / r
        )
        rows += [ca.jacobian(roll_rate, nu), ca.jacobian(steer_rate_solution, nu)]
    jac = ca.vertcat(*rows)  # (8, 3)
    djac = ca.vertcat(*[ca.jacobian(jac[j, :], phi[j // 2]).T for j in range(8)])
    return ca.Function("C", [phi, psi], [jac]), ca.Function("dC", [phi, psi], [djac])
