"""Reduced (constrained) dynamics in the task space: eq. (12),

.. math::  A(\\phi)\\, \\dot\\nu + B(\\phi, \\nu) + C^T M_f = C^T \\tau

with the generalized velocities of the planar multibody model ``v = T nu``,
``T = [I_3; C(phi)]`` (planar base, then the 8 joints), and ``M(q)``, ``h(q, v)``
the joint-space mass matrix and nonlinear effects of the URDF model (pinocchio):

.. math::  A = T^T M T, \\qquad B = T^T (M \\dot T \\nu + h)

The printed B of the paper is wrong (design.md); this is the corrected form.
Constraint forces do no work on admissible motions, so projecting the
joint-space equations through T eliminates them.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from allocator.model.kinematics import JOINT_NAMES, STEER
from allocator.model.urdf import vehicle_urdf
from allocator.model.vehicle import Vehicle

_COS_SIN = np.array([0.0, np.pi / 2])  # cos(phi - _COS_SIN) = (cos phi, sin phi)


class ReducedDynamics:
    """Evaluates A (3, 3) and B (3,) of eq. (12) for one vehicle.

    The model's base is a pinocchio planar joint whose velocity is the body twist
    ``nu = (vx, vy, wz)`` [m/s, m/s, rad/s] in the body frame. Gravity is off:
    the ground carries it and it does no work in the plane.

    Args:
        vehicle: the vehicle description.
        massless_casters: build the model with massless steering links and wheels
            (only their spin and vertical inertias), as in design.md's analytic check.
    """

    def __init__(self, vehicle: Vehicle, massless_casters: bool = False):
        self.vehicle = vehicle
        self.model = pin.buildModelFromXML(
            vehicle_urdf(vehicle, massless_casters), pin.JointModelPlanar()
        )
        self.model.gravity.setZero()
        self.data = self.model.createData()
        ids = [self.model.getJointId(name) for name in JOINT_NAMES]
        self.v_index = np.array([self.model.joints[j].idx_v for j in ids])  # (8,) into v
        steer_q = [self.model.joints[j].idx_q for j in ids[1::2]]
        self._steer_q = np.array([[i, i + 1] for i in steer_q]).ravel()  # (cos, sin) slots in q
        self._q = pin.neutral(self.model)
        self._projection = np.zeros((self.model.nv, 3))  # T, (11, 3)
        self._projection[:3] = np.eye(3)
        self._lower = np.tril(np.ones((self.model.nv, self.model.nv), dtype=bool), -1)

    def configuration(self, steer: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pinocchio configuration (nq,): base at the origin, steering angles (4,) [rad],
        wheel angles 0 (the wheels are axisymmetric: their angle does not enter A, B)."""
        q = self._q.copy()
        q[self._steer_q] = np.cos(steer[:, None] - _COS_SIN).ravel()
        return q

    def mass_matrix(self, steer: NDArray[np.float64]) -> NDArray[np.float64]:
        """Joint-space mass matrix M(q), (11, 11), symmetric."""
        return self._symmetric(pin.crba(self.model, self.data, self.configuration(steer)))

    def compute(
        self, steer: NDArray[np.float64], twist_body: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A (3, 3) [kg, kg m, kg m^2] and B (3,) [N, N, N m] at the given state.

        Args:
            steer: (4,) steering angles phi_i [rad].
            twist_body: (3,) body twist nu [m/s, m/s, rad/s].
        """
        jac, djac = self.vehicle.kinematics.jacobian_and_dsteer(steer)
        steer_rate = jac[STEER] @ twist_body  # (4,) [rad/s]
        q = self.configuration(steer)
        projection = self._projection
        projection[self.v_index] = jac
        velocity = projection @ twist_body
        acceleration = np.zeros(self.model.nv)  # Tdot nu: only joint rows
        acceleration[self.v_index] = (djac @ twist_body) * np.repeat(steer_rate, 2)
        # rnea(q, v, Tdot nu) = M Tdot nu + h(q, v)
        bias = pin.rnea(self.model, self.data, q, velocity, acceleration)
        inertia = projection.T @ self._symmetric(pin.crba(self.model, self.data, q)) @ projection
        return inertia, projection.T @ bias

    def _symmetric(self, upper: NDArray[np.float64]) -> NDArray[np.float64]:
        """Fill the lower triangle of crba's upper-triangular M."""
        return np.where(self._lower, upper.T, upper)

    def joint_velocity(
        self, steer: NDArray[np.float64], twist_body: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Generalized velocity v = T nu, (11,), consistent with the constraints."""
        jac = self.vehicle.kinematics.jacobian(steer)
        v = np.zeros(self.model.nv)
        v[:3] = twist_body
        v[self.v_index] = jac @ twist_body
        return v
