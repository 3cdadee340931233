"""Dead reckoning: the pose is the integral of the body twist (no other sensor)."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle):
    """Wrap an angle [rad] (float or array) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def integrate_pose(pose: np.ndarray, twist_body: np.ndarray, dt: float) -> None:
    """Advance ``pose`` (x, y, psi) in W [m, m, rad] in place by the body twist
    (vx, vy, wz) held for ``dt`` [s], rotating with the midpoint heading."""
    vx, vy, wz = twist_body.tolist()
    heading = pose[2] + 0.5 * wz * dt
    cos, sin = math.cos(heading), math.sin(heading)
    pose[0] += (cos * vx - sin * vy) * dt
    pose[1] += (sin * vx + cos * vy) * dt
    pose[2] += wz * dt
