"""What the law tracks and how hard: the desired state of one instant (:class:`Reference`)
and the PD gains (:class:`Gains`) of eq. (21)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from allocator.errors import InputError
from allocator.validation import as_vector


@dataclass(frozen=True)
class Gains:
    """Diagonal PD gains of eq. (21), per task axis (x, y, psi).

    Attributes:
        kp: (3,) [1/s^2]
        kd: (3,) [1/s]
    """

    kp: tuple[float, ...] = (4.0, 4.0, 4.0)
    kd: tuple[float, ...] = (4.0, 4.0, 4.0)

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            gains = as_vector(name, getattr(self, name), 3)
            if np.any(gains < 0.0):
                raise InputError(name, f"gains must be >= 0. Got: {gains.tolist()}")
            object.__setattr__(self, name, tuple(gains))


class Reference(NamedTuple):
    """A desired state of the trajectory at one instant, world frame W.

    Attributes:
        pose: (3,) X_d = (x, y, psi) [m, m, rad]
        velocity: (3,) Xdot_d [m/s, m/s, rad/s]
        acceleration: (3,) Xddot_d [m/s^2, m/s^2, rad/s^2]
    """

    pose: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
