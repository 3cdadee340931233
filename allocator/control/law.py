"""Computed-torque PD law in the task space (paper eq. 21-22).

.. math::

    u &= \\ddot X_d + K_D (\\dot X_d - \\dot{\\hat X}) + K_P (X_d - \\hat X) \\\\
    F &= A \\dot\\nu_{cmd} + B, \\qquad \\tau_{ff} = M_f(\\dot q)

``X = (x, y, psi)`` is the pose in the world frame W, so u is a world-frame
acceleration. Eq. (12) is written in the body twist ``nu = R(psi)^T Xdot``, so the
law converts exactly: ``nudot_cmd = R^T u_xy + wz (vy, -vx)`` for the linear part
(the derivative of R^T), ``alpha = u_psi`` for the yaw. The desired body wrench F
[N, N, N m] is what the allocator distributes over the 8 motors.

Friction: eq. (22) adds ``C^T M_f`` to F and lets the pseudo-inverse spread it. We
compensate the drive-train friction joint by joint instead, ``tau = tau_alloc +
M_f(qdot)``, which satisfies eq. (12) the same way (``C^T tau = F + C^T M_f``) but
gives each motor exactly its own friction. The difference matters on a wheel that
the allocator unloads: with the task-space term it is left braking against its
own drive train and locks on low friction; with the joint term it rolls freely.
The same compensation serves every mode.

Bounded position feedback (issue 14: a reference 50 m away drove the vehicle at
2.61 m/s, above its 2 m/s limit): ``u`` tracks the velocity
``v_c = \\dot X_d + K_D^{-1} K_P e`` (``u = \\ddot X_d + K_D (v_c - \\dot{\\hat X})``), so
where ``|v_c|`` (x, y together) would exceed :data:`MAX_COMMANDED_SPEED`, or the yaw
part :data:`MAX_COMMANDED_YAW_RATE`, the position error e fed back is scaled by the
``s`` in [0, 1) that puts ``v_c`` on the bound: a far reference is approached at the
vehicle's speed limit, whatever the gains. ``pose_error`` stays the unscaled error.
On an ordinary run the bound is never reached and the arithmetic is the same.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.control.reference import Gains, Reference
from allocator.control.trajectory import MAX_SPEED
from allocator.model.vehicle import Vehicle
from allocator.validation import as_vector

if TYPE_CHECKING:
    from allocator.model.dynamics import ReducedDynamics

#: [m/s] largest speed the position feedback commands, ``|v_c|`` (the trajectories' limit)
MAX_COMMANDED_SPEED = MAX_SPEED
#: [rad/s] largest yaw rate it commands (trajectories hold the heading: yaw rate 0)
MAX_COMMANDED_YAW_RATE = 2.0


def feedback_scale(velocity: tuple[float, ...], feedback: tuple[float, ...], bound: float) -> float:
    """The largest ``s`` in [0, 1] with ``|velocity + s feedback| <= bound``: 1 if it
    already holds, 0 if ``|velocity| >= bound``, else the root of the quadratic (on
    the feedback's direction, so an error of 1e300 m gives the same direction).

    Args:
        velocity: the reference velocity ``Xdot_d`` (entries of one bound).
        feedback: the position feedback's velocity ``K_D^-1 K_P e``, same entries.
        bound: the speed bound [m/s or rad/s].
    """
    limit = bound * bound
    if sum((v + f) * (v + f) for v, f in zip(velocity, feedback, strict=True)) <= limit:
        return 1.0
    aa = sum(v * v for v in velocity)
    peak = max(abs(f) for f in feedback)
    if aa >= limit or not peak > 0.0:
        return 0.0
    unit = [f / peak for f in feedback]  # entries in [-1, 1]: no overflow below
    norm = math.sqrt(sum(u * u for u in unit))
    along = sum(v * u for v, u in zip(velocity, unit, strict=True)) / norm
    reach = math.sqrt(max(0.0, along * along - (aa - limit))) - along  # [m/s] on the bound
    return min(1.0, max(0.0, reach / (peak * norm)))


class ControlOutput(NamedTuple):
    """Output of one control-law evaluation.

    Attributes:
        wrench: (3,) desired body wrench F [N, N, N m] (eq. 22 without the friction
            term, body frame): what the contacts must deliver.
        feedforward: (8,) joint friction compensation M_f(qdot) [N m] (zeros if off).
        acceleration_body: (3,) commanded body acceleration nudot_cmd.
        pose_error: (3,) X_d - X_hat in W, heading wrapped to (-pi, pi].
    """

    wrench: NDArray[np.float64]
    feedforward: NDArray[np.float64]
    acceleration_body: NDArray[np.float64]
    pose_error: NDArray[np.float64]


class ComputedTorqueLaw:
    """Feedback linearization with a PD outer loop (eq. 21, 22).

    Args:
        vehicle: the vehicle description.
        gains: K_P, K_D.
        friction_compensation: output the drive-train friction at the measured joint
            rates as feedforward torques.
        dynamics: a :class:`ReducedDynamics` to share; built from ``vehicle`` if None.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        gains: Gains | None = None,
        friction_compensation: bool = True,
        dynamics: ReducedDynamics | None = None,
    ):
        self.vehicle = vehicle
        self.gains = gains or Gains()
        # Python floats: the same arithmetic as numpy's float64, and an overflow of
        # an absurd error is inf, not a warning
        self._kp = tuple(float(k) for k in self.gains.kp)
        self._kd = tuple(float(k) for k in self.gains.kd)
        self.friction_compensation = friction_compensation
        self._no_feedforward = np.zeros(8)
        if dynamics is None:  # pinocchio is loaded here, not by importing ControlOutput
            from allocator.model.dynamics import ReducedDynamics

            dynamics = ReducedDynamics(vehicle)
        self.dynamics = dynamics

    def compute(
        self,
        reference: Reference,
        pose: ArrayLike,
        twist_body: ArrayLike,
        steer: ArrayLike,
        joint_rate: ArrayLike | None = None,
    ) -> ControlOutput:
        """Desired body wrench from the estimated state.

        Args:
            reference: desired pose, velocity, acceleration in W.
            pose: (3,) estimated pose X_hat in W.
            twist_body: (3,) estimated body twist nu_hat.
            steer: (4,) steering angles [rad].
            joint_rate: (8,) measured joint rates [rad/s] for the friction term
                (required if friction compensation is on).
        """
        # without friction compensation the joint rates are not used
        rate = as_vector("joint_rate", joint_rate, 8) if self.friction_compensation else np.zeros(8)
        return self._compute(
            reference,
            as_vector("pose", pose, 3),
            as_vector("twist_body", twist_body, 3),
            as_vector("steer", steer, 4),
            rate,
        )

    def _compute(
        self,
        reference: Reference,
        pose: NDArray[np.float64],
        twist_body: NDArray[np.float64],
        steer: NDArray[np.float64],
        joint_rate: NDArray[np.float64],
    ) -> ControlOutput:
        """:meth:`compute` without input checks."""
        # 3-vectors in Python floats: a numpy call per scalar operation costs more here
        x, y, psi = pose.tolist()
        vx, vy, wz = twist_body.tolist()
        xd, yd, psid = reference.pose.tolist()
        vxd, vyd, wzd = reference.velocity.tolist()
        axd, ayd, alphad = reference.acceleration.tolist()
        (kpx, kpy, kpz), (kdx, kdy, kdz) = self._kp, self._kd
        cos, sin = math.cos(psi), math.sin(psi)
        error = (xd - x, yd - y, math.pi - (math.pi - (psid - psi)) % (2.0 * math.pi))  # wrap_angle
        ex, ey, ez = error
        # the velocity the position feedback commands, bounded (module docstring)
        fx = kpx / kdx * ex if kdx > 0.0 else 0.0  # kd = 0 only where kp = 0 (Gains)
        fy = kpy / kdy * ey if kdy > 0.0 else 0.0
        fz = kpz / kdz * ez if kdz > 0.0 else 0.0
        if (vxd + fx) * (vxd + fx) + (vyd + fy) * (vyd + fy) > MAX_COMMANDED_SPEED**2:
            scale = feedback_scale((vxd, vyd), (fx, fy), MAX_COMMANDED_SPEED)
            ex, ey = scale * ex, scale * ey
        if abs(wzd + fz) > MAX_COMMANDED_YAW_RATE:
            ez = feedback_scale((wzd,), (fz,), MAX_COMMANDED_YAW_RATE) * ez
        ux = axd + kdx * (vxd - (cos * vx - sin * vy)) + kpx * ex
        uy = ayd + kdy * (vyd - (sin * vx + cos * vy)) + kpy * ey
        uz = alphad + kdz * (wzd - wz) + kpz * ez
        accel_body = np.array([cos * ux + sin * uy + wz * vy, -sin * ux + cos * uy - wz * vx, uz])
        pose_error = np.array(error)
        inertia, bias = self.dynamics.compute(steer, twist_body)
        feedforward = (
            self.vehicle.friction_torque(joint_rate)
            if self.friction_compensation
            else self._no_feedforward
        )
        return ControlOutput(inertia @ accel_body + bias, feedforward, accel_body, pose_error)
