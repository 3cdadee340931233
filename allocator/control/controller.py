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
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike

from allocator.allocation import AllocationMode, Allocator, AllocatorConfig
from allocator.control.backend import COMPILED, DEFAULT_BACKEND, checked_backend
from allocator.control.law import ComputedTorqueLaw, Gains, Reference
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.control.period import MAX_JOINT_RATE as MAX_JOINT_RATE  # re-exported (API)
from allocator.control.period import PeriodOutput as PeriodOutput  # re-exported (API)
from allocator.control.period import checked_frame
from allocator.control.period import checked_reference as checked_reference  # re-exported
from allocator.errors import UnknownModeError, shown
from allocator.estimation.estimator import EstimatorConfig, SlipEstimator
from allocator.estimation.friction import FrictionConfig, FrictionEstimator, as_friction_config
from allocator.estimation.odometry import integrate_pose
from allocator.model.kinematics import STEER
from allocator.model.vehicle import Vehicle

if TYPE_CHECKING:
    from allocator.control.compiled import (
        CompiledAllocator,
        CompiledEstimator,
        CompiledFriction,
        CompiledPeriod,
    )
    from allocator.control.settings import ControllerSettings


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
        backend: ``"numpy"`` (the reference) or ``"compiled"`` (the C++ kernels of
            ``allocator._core``, :mod:`allocator.control.compiled`): the same periods
            up to round-off (:mod:`allocator.control.backend`).
        friction: the per-wheel friction estimate's settings
            (:mod:`allocator.estimation.friction`): estimated in every mode, used by
            the qp mode's pyramids if ``use_in_qp``.

    Raises:
        InputError: an unknown backend; UnknownModeError, UnknownSolverError: as
            :meth:`switch`.
    """

    @classmethod
    def from_settings(
        cls,
        vehicle: Vehicle,
        mode: ControllerMode | str,
        settings: ControllerSettings,
        pose: ArrayLike = (0.0, 0.0, 0.0),
        backend: str | None = None,
    ) -> Controller:
        """Build from :class:`~allocator.control.settings.ControllerSettings`; ``backend``
        overrides the settings' one."""
        return cls(
            vehicle,
            mode,
            settings.gains,
            settings.estimator,
            settings.allocator,
            settings.solver,
            pose,
            settings.friction_compensation,
            backend=settings.backend if backend is None else backend,
            friction=settings.friction,
        )

    def switch_settings(self, mode: ControllerMode | str, settings: ControllerSettings) -> None:
        """:meth:`switch` from :class:`~allocator.control.settings.ControllerSettings`."""
        self.switch(mode, settings.gains, settings.allocator, settings.solver)

    def __init__(
        self,
        vehicle: Vehicle,
        mode: ControllerMode | str = ControllerMode.QP,
        gains: Gains | None = None,
        estimator: EstimatorConfig | None = None,
        allocator: AllocatorConfig | None = None,
        solver: str = "daqp",
        pose: ArrayLike = (0.0, 0.0, 0.0),
        friction_compensation: bool = True,
        *,
        backend: str = DEFAULT_BACKEND,
        friction: FrictionConfig | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.backend = checked_backend(backend)
        self.friction_config = as_friction_config(friction)
        estimator_config = estimator or EstimatorConfig()
        mu = None if allocator is None else allocator.mu
        #: the friction estimate; its nominal mu is the qp mode's configured one
        self.friction: FrictionEstimator | CompiledFriction = FrictionEstimator(
            vehicle,
            self.friction_config,
            mu,
            (estimator_config.roll_slip_floor, estimator_config.steer_slip_floor),
        )
        self._compiled: CompiledPeriod | None = None
        self.estimator: SlipEstimator | CompiledEstimator
        self.allocator: Allocator | CompiledAllocator
        if self.backend == COMPILED:  # estimator, law and allocator on allocator._core
            from allocator.control.compiled import CompiledPeriod

            self._compiled = CompiledPeriod(
                vehicle, estimator, friction_compensation, pose, self.friction
            )
            self.estimator = self._compiled.estimator
            self.friction = self._compiled.friction
        else:
            self.estimator = SlipEstimator(vehicle, estimator, pose)
            self.law = ComputedTorqueLaw(vehicle, gains, friction_compensation)
            self._no_slip = np.zeros(8)
        self.switch(mode, gains, allocator, solver)
        self.reset(pose)

    def switch(
        self,
        mode: ControllerMode | str,
        gains: Gains | None = None,
        allocator: AllocatorConfig | None = None,
        solver: str = "daqp",
    ) -> None:
        """Change mode, gains and allocator from the next period. The estimator (pose,
        window), the naive odometry and the dynamics model carry over; the allocator
        starts without memory.

        Raises:
            UnknownModeError, UnknownSolverError: naming the bad value; nothing changes.
        """
        if mode not in CONTROLLER_MODES:
            choices = ", ".join(CONTROLLER_MODES)
            raise UnknownModeError(
                f"mode: unknown controller mode {shown(mode)}; choose one of {choices}"
            )
        mode = ControllerMode(mode)
        if self._compiled is not None:
            self.allocator, self.mode = self._compiled.switch(mode, gains, allocator, solver), mode
            return
        allocator = allocator or AllocatorConfig()
        if mode in (ControllerMode.NAIVE, ControllerMode.PD):
            allocator = replace(allocator, null_space_gain=(0.0, 0.0))
        allocation = AllocationMode.QP if mode is ControllerMode.QP else AllocationMode.PINV
        new_allocator = Allocator(self.vehicle, allocation, solver, allocator)
        self.law = ComputedTorqueLaw(
            self.vehicle, gains, self.law.friction_compensation, self.law.dynamics
        )
        self.allocator, self.mode = new_allocator, mode
        self._uses_slip = mode in (ControllerMode.PINV, ControllerMode.QP)
        self._friction_in_qp = mode is ControllerMode.QP and self.friction_config.use_in_qp
        self._mu_pyramid = float(self.vehicle.mu if allocator.mu is None else allocator.mu)

    def reset(self, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Restart from ``pose`` with no memory of earlier periods."""
        self.estimator.reset(pose)
        self.allocator.reset()
        self.friction.reset()
        self.naive_pose = self.estimator.pose.copy()

    def step(self, q: ArrayLike, qdot: ArrayLike, dt: float, reference: Reference) -> PeriodOutput:
        """Torques for one encoder frame.

        Args:
            q: (8,) joint positions [rad], finite.
            qdot: (8,) joint rates [rad/s], each within +-:data:`MAX_JOINT_RATE`.
            dt: time since the previous frame [s], in
                [:data:`~allocator.validation.MIN_PERIOD`,
                :data:`~allocator.validation.MAX_PERIOD`].
            reference: desired pose, velocity and acceleration in W (finite (3,) each).

        Raises:
            InputError: naming the argument; nothing changes (the estimator has not
                seen the frame). Any accepted input gives finite torques within the
                motor limits.
        """
        if self._compiled is not None:
            return self._compiled.step(q, qdot, dt, reference, self.naive_pose)
        q, qdot, dt, reference = checked_frame(q, qdot, dt, reference)
        # the numpy backend's parts (the compiled ones returned above); cast: a no-op
        estimator = cast(SlipEstimator, self.estimator)
        allocator = cast(Allocator, self.allocator)
        friction_estimator = cast(FrictionEstimator, self.friction)
        steer = q[STEER]
        estimate = estimator.estimate(q, qdot, dt, integrate=True)
        integrate_pose(self.naive_pose, estimate.twist_naive, dt)  # every period: modes may switch
        if self.mode is ControllerMode.NAIVE:
            twist, pose = estimate.twist_naive, self.naive_pose.copy()
        else:
            twist, pose = estimate.twist, estimate.pose
        control = self.law._compute(reference, pose, twist, steer, estimator.feedforward_rates)
        slip = estimate.slip if self._uses_slip else self._no_slip
        friction = friction_estimator.update(
            qdot,
            steer,
            estimate.jacobian,
            estimate.twist,
            estimate.joint_rate_pred,
            estimate.slip,
            estimate.subset,
            dt,
        )
        load = (
            friction_estimator.pyramid_loads(friction, self._mu_pyramid)
            if self._friction_in_qp
            else self.vehicle.normal_load_static
        )
        allocation = allocator._allocate(
            control.wrench, steer, slip, load, estimate.jacobian, control.feedforward
        )
        friction_estimator.command(allocation.torques)
        estimator.distrust(friction.distrusted)  # eq. N8: from the next frame
        return PeriodOutput(
            allocation.torques, pose, twist, estimate, control, allocation, friction
        )
