"""Dead reckoning: the pose is the integral of the body twist (no other sensor)."""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import NDArray


@overload
def wrap_angle(angle: float) -> float: ...
@overload
def wrap_angle(angle: NDArray[np.float64]) -> NDArray[np.float64]: ...
def wrap_angle(angle: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Wrap an angle [rad] (float or array) to (-pi, pi]."""
    wrapped: float | NDArray[np.float64] = np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
    return wrapped


def integrate_pose(pose: NDArray[np.float64], twist_body: NDArray[np.float64], dt: float) -> None:
    """Advance ``pose`` (x, y, psi) in W [m, m, rad] in place by the body twist
    (vx, vy, wz) held for ``dt`` [s], rotating with the midpoint heading."""
    vx, vy, wz = twist_body.tolist()
    heading = pose[2] + 0.5 * wz * dt
    cos, sin = math.cos(heading), math.sin(heading)
    pose[0] += (cos * vx - sin * vy) * dt
    pose[1] += (sin * vx + cos * vy) * dt
    pose[2] += wz * dt
