"""What one control period takes and produces, shared by the controller's backends:
the checks of an encoder frame and its reference, and :class:`PeriodOutput`."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.allocation import Allocation
from allocator.control.law import ControlOutput
from allocator.control.reference import Reference
from allocator.errors import InputError
from allocator.estimation.estimator import Estimate
from allocator.estimation.friction import FrictionEstimate
from allocator.validation import as_bounded_vector, as_period, as_vector

#: [rad/s] largest joint rate :meth:`Controller.step` accepts: far above any wheel or
#: steering motor (the paper's drivers stop at 50 rad/s); a frame beyond it is garbage.
MAX_JOINT_RATE = 1e4


def checked_reference(reference: Any) -> Reference:
    """``reference`` as a :class:`Reference` of three finite (3,) float arrays.

    Raises:
        InputError: naming ``reference`` or the field (``reference.velocity: ...``).
    """
    try:
        pose, velocity, acceleration = reference
    except (TypeError, ValueError):
        raise InputError(
            "reference",
            f"must be a Reference(pose, velocity, acceleration). Got: {type(reference).__name__}",
        ) from None
    return Reference(
        as_vector("reference.pose", pose, 3),
        as_vector("reference.velocity", velocity, 3),
        as_vector("reference.acceleration", acceleration, 3),
    )


def checked_frame(
    q: ArrayLike, qdot: ArrayLike, dt: float, reference: object
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, Reference]:
    """The inputs of :meth:`Controller.step` checked and converted: q (8,) [rad] finite,
    qdot (8,) [rad/s] within +-:data:`MAX_JOINT_RATE`, dt [s] a period
    (:func:`~allocator.validation.as_period`), reference (:func:`checked_reference`).

    Raises:
        InputError: naming the first bad argument.
    """
    return (
        as_vector("q", q, 8),
        as_bounded_vector("qdot", qdot, 8, MAX_JOINT_RATE, " rad/s"),
        as_period("dt", dt),
        checked_reference(reference),
    )


class PeriodOutput(NamedTuple):
    """What one control period produced.

    Attributes:
        torques: (8,) motor torque command [N m].
        pose: (3,) the pose fed back to the law (x, y, psi) in W.
        twist: (3,) the body twist fed back to the law.
        estimate: the estimator's full result (subset, slip, ...).
        control: the law's output (body wrench, errors).
        allocation: the allocator's result (status, timing, residual).
        friction: the per-wheel friction estimate (None from the oracle, which knows mu).
    """

    torques: NDArray[np.float64]
    pose: NDArray[np.float64]
    twist: NDArray[np.float64]
    estimate: Estimate
    control: ControlOutput
    allocation: Allocation
    friction: FrictionEstimate | None = None
