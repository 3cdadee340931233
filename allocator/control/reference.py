"""What the law tracks and how hard: the desired state of one instant (:class:`Reference`)
and the PD gains (:class:`Gains`) of eq. (21)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from allocator.errors import InputError
from allocator.validation import as_vector

#: [1/s^2] largest K_P: a natural frequency of 100 rad/s, far above what the motors
#: follow (the paper uses 4); larger gains only make the law bang-bang at the limits
MAX_KP = 1e4
#: [1/s] largest K_D: K_D dt <= 0.2 at 500 Hz, inside the discrete loop's stable range
MAX_KD = 100.0


@dataclass(frozen=True)
class Gains:
    """Diagonal PD gains of eq. (21), per task axis (x, y, psi).

    Ranges (issue 14: gains up to the largest double were accepted): ``0 <= kp <=``
    :data:`MAX_KP`, ``0 <= kd <=`` :data:`MAX_KD`, and ``kd > 0`` on every axis with
    ``kp > 0`` (an undamped axis oscillates for ever, and the law bounds the velocity
    its position feedback commands, ``K_D^-1 K_P e``). From a file, a wire message or
    code alike.

    Attributes:
        kp: (3,) [1/s^2]
        kd: (3,) [1/s]
    """

    kp: tuple[float, ...] = (4.0, 4.0, 4.0)
    kd: tuple[float, ...] = (4.0, 4.0, 4.0)

    def __post_init__(self) -> None:
        for name, high in (("kp", MAX_KP), ("kd", MAX_KD)):
            gains = as_vector(name, getattr(self, name), 3)
            if np.any(gains < 0.0):
                raise InputError(name, f"gains must be >= 0. Got: {gains.tolist()}")
            if np.any(gains > high):
                raise InputError(name, f"gains must be <= {high:g}. Got: {gains.tolist()}")
            object.__setattr__(self, name, tuple(gains))
        undamped = [k for k in range(3) if self.kp[k] > 0.0 and self.kd[k] == 0.0]
        if undamped:
            raise InputError(
                "kd",
                f"must be > 0 on every axis with kp > 0 (undamped: axis {undamped[0]}). "
                f"Got: kp {list(self.kp)}, kd {list(self.kd)}",
            )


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
