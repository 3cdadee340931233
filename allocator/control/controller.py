"""One control period, encoder frame -> torques: estimator, control law, allocator.

The four modes are an ablation from the classic baseline to ours; everything but
the mode (gains, vehicle, trajectory) is shared:

===========  =================================  =====================================
mode         feedback (twist, pose)             allocation
===========  =================================  =====================================
``naive``    least squares over all 8 joints    pseudo-inverse, no slip term
``pd``       minimum-variance subset (eq. 18)   pseudo-inverse, no slip term
``pinv``     minimum-variance subset            pseudo-inverse + N K_1 S (eq. 25)
``qp``       minimum-variance subset            slip-weighted QP with friction cones
===========  =================================  =====================================
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from allocator.allocation import Allocation, AllocationMode, Allocator, AllocatorConfig
from allocator.control.law import ComputedTorqueLaw, ControlOutput, Gains, Reference
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.errors import InputError, UnknownModeError
from allocator.estimation.estimator import Estimate, EstimatorConfig, SlipEstimator
from allocator.model.kinematics import STEER
from allocator.estimation.odometry import integrate_pose
from allocator.validation import as_bounded_vector, as_period, as_vector
from allocator.model.vehicle import Vehicle

#: [rad/s] largest joint rate :meth:`Controller.step` accepts: far above any wheel or
#: steering motor (the paper's drivers stop at 50 rad/s); a frame beyond it is garbage.
MAX_JOINT_RATE = 1e4


def checked_reference(reference) -> Reference:
    """``reference`` as a :class:`Reference` of three finite (3,) float arrays.

    Raises:
        InputError: naming ``reference`` or the field (``reference.velocity: ...``).
    """
    try:
        pose, velocity, acceleration = reference
    except (TypeError, ValueError):
        raise InputError("reference", "must be a Reference(pose, velocity, acceleration). "
                         f"Got: {type(reference).__name__}") from None
    return Reference(as_vector("reference.pose", pose, 3),
                     as_vector("reference.velocity", velocity, 3),
                     as_vector("reference.acceleration", acceleration, 3))


class PeriodOutput(NamedTuple):
    """What one control period produced.

    Attributes:
        torques: (8,) motor torque command [N m].
        pose: (3,) the pose fed back to the law (x, y, psi) in W.
        twist: (3,) the body twist fed back to the law.
        estimate: the estimator's full result (subset, slip, ...).
        control: the law's output (body wrench, errors).
        allocation: the allocator's result (status, timing, residual).
    """

    torques: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    estimate: Estimate
    control: ControlOutput
    allocation: Allocation


class Controller:
    """Closes the loop for one vehicle in one mode.

    Args:
        vehicle: the vehicle description.
        mode: a :class:`ControllerMode` or its name.
        gains: PD gains (the same for every mode in a comparison).
        estimator: estimator settings.
        allocator: allocator settings; the pseudo-inverse modes without the slip
            term use it with ``null_space_gain = (0, 0)``.
        solver: QP backend for the qp mode.
        pose: initial pose (x, y, psi) in W.
        friction_compensation: add the drive-train friction ``M_f(qdot)`` to the
            allocated torques as a joint feedforward.
    """

    @classmethod
    def from_settings(cls, vehicle: Vehicle, mode: ControllerMode | str, settings,
                      pose=(0.0, 0.0, 0.0)) -> "Controller":
        """Build from :class:`~allocator.control.settings.ControllerSettings`."""
        return cls(vehicle, mode, settings.gains, settings.estimator, settings.allocator,
                   settings.solver, pose, settings.friction_compensation)

    def switch_settings(self, mode: ControllerMode | str, settings) -> None:
        """:meth:`switch` from :class:`~allocator.control.settings.ControllerSettings`."""
        self.switch(mode, settings.gains, settings.allocator, settings.solver)

    def __init__(self, vehicle: Vehicle, mode: ControllerMode | str = ControllerMode.QP,
                 gains: Gains | None = None, estimator: EstimatorConfig | None = None,
                 allocator: AllocatorConfig | None = None,
                 solver: str = "daqp", pose=(0.0, 0.0, 0.0), friction_compensation: bool = True):
        self.vehicle = vehicle
        self.estimator = SlipEstimator(vehicle, estimator, pose)
        self.law = ComputedTorqueLaw(vehicle, gains, friction_compensation)
        self._no_slip = np.zeros(8)
        self.switch(mode, gains, allocator, solver)
        self.reset(pose)

    def switch(self, mode: ControllerMode | str, gains: Gains | None = None,
               allocator: AllocatorConfig | None = None, solver: str = "daqp") -> None:
        """Change mode, gains and allocator from the next period. The estimator (pose,
        window), the naive odometry and the dynamics model carry over; the allocator
        starts without memory.

        Raises:
            UnknownModeError, UnknownSolverError: naming the bad value; nothing changes.
        """
        if mode not in CONTROLLER_MODES:
            raise UnknownModeError(
                f"mode: unknown controller mode {mode!r}; choose one of {', '.join(CONTROLLER_MODES)}")
        mode = ControllerMode(mode)
        allocator = allocator or AllocatorConfig()
        if mode in (ControllerMode.NAIVE, ControllerMode.PD):
            allocator = replace(allocator, null_space_gain=(0.0, 0.0))
        allocation = AllocationMode.QP if mode is ControllerMode.QP else AllocationMode.PINV
        new_allocator = Allocator(self.vehicle, allocation, solver, allocator)
        self.law = ComputedTorqueLaw(self.vehicle, gains, self.law.friction_compensation,
                                     self.law.dynamics)
        self.allocator, self.mode = new_allocator, mode
        self._uses_slip = mode in (ControllerMode.PINV, ControllerMode.QP)

    def reset(self, pose=(0.0, 0.0, 0.0)) -> None:
        """Restart from ``pose`` with no memory of earlier periods."""
        self.estimator.reset(pose)
        self.allocator.reset()
        self.naive_pose = self.estimator.pose.copy()

    def step(self, q, qdot, dt, reference: Reference) -> PeriodOutput:
        """Torques for one encoder frame.

        Args:
            q: (8,) joint positions [rad], finite.
            qdot: (8,) joint rates [rad/s], each within +-:data:`MAX_JOINT_RATE`.
            dt: time since the previous frame [s], in
                [:data:`~allocator.validation.MIN_PERIOD`, :data:`~allocator.validation.MAX_PERIOD`].
            reference: desired pose, velocity and acceleration in W (finite (3,) each).

        Raises:
            InputError: naming the argument; nothing changes (the estimator has not
                seen the frame). Any accepted input gives finite torques within the
                motor limits.
        """
        q = as_vector("q", q, 8)
        qdot = as_bounded_vector("qdot", qdot, 8, MAX_JOINT_RATE, " rad/s")
        dt = as_period("dt", dt)
        reference = checked_reference(reference)
        steer = q[STEER]
        estimate = self.estimator.estimate(q, qdot, dt, integrate=True)
        integrate_pose(self.naive_pose, estimate.twist_naive, dt)  # every period: modes may switch
        if self.mode is ControllerMode.NAIVE:
            twist, pose = estimate.twist_naive, self.naive_pose.copy()
        else:
            twist, pose = estimate.twist, estimate.pose
        control = self.law._compute(reference, pose, twist, steer, qdot)
        slip = estimate.slip if self._uses_slip else self._no_slip
        allocation = self.allocator._allocate(control.wrench, steer, slip, self.vehicle.normal_load_static,
                                              estimate.jacobian, control.feedforward)
        return PeriodOutput(allocation.torques, pose, twist, estimate, control, allocation)
