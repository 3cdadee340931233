"""The wire's value types: one NamedTuple per message kind of ``pcv_proto/pcv.proto``.

Numpy arrays, strings and numbers; trajectory segments are
:mod:`allocator.control.trajectory` values and gains :class:`~allocator.control.law.Gains`.
:mod:`allocator.wire.codec` converts them to and from protobuf and checks them.
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from allocator.allocation.result import AllocationStatus
from allocator.control.modes import ControllerMode
from allocator.control.reference import Gains
from allocator.control.trajectory import Trajectory
from allocator.errors import InputError
from allocator.validation import NAME_PATTERN

if TYPE_CHECKING:
    from allocator.control.period import PeriodOutput

__all__ = [
    "MAX_STAMP",
    "MAX_STATES",
    "NAME_PATTERN",
    "SCHEMA_VERSION",
    "SUPPORTED_VERSIONS",
    "TRAJECTORY_ACTIONS",
    "AllocatorState",
    "AllocatorStates",
    "DriverFlags",
    "EncoderFrame",
    "GroundTruth",
    "ModeReply",
    "ModeRequest",
    "PeriodTimings",
    "TorqueCommand",
    "TrajectoryAction",
    "TrajectoryUpdate",
]

SCHEMA_VERSION = 1  #: version written by :func:`encode`
SUPPORTED_VERSIONS = (1,)  #: versions :func:`decode` accepts
#: [s] largest stamp accepted (about 317 years: Unix time fits, and in ns a uint64)
MAX_STAMP = 1e10
#: the most states of one :class:`AllocatorStates` (a reader rejects more)
MAX_STATES = 1000


class TrajectoryAction(StrEnum):
    """What a :class:`TrajectoryUpdate` does to the current trajectory
    (``pcv.v1.TrajectoryAction`` on the wire)."""

    REPLACE = "replace"  #: drop the current trajectory, follow this one
    APPEND = "append"  #: chain the segments after the current trajectory's end


TRAJECTORY_ACTIONS = tuple(TrajectoryAction)  #: the actions (:class:`TrajectoryAction` members)


class DriverFlags(NamedTuple):
    """Per-joint driver status over one period, each (8,) bool in joint order
    (the fields of :class:`pcv_sim.motor_driver.DriverFlags`)."""

    saturated: NDArray[np.bool_]
    back_emf_limited: NDArray[np.bool_]
    watchdog_tripped: NDArray[np.bool_]


class EncoderFrame(NamedTuple):
    """One period's encoder readings (the fields of :class:`pcv_sim.plant.EncoderFrame`
    and the vehicle id).

    Attributes:
        vehicle: vehicle id (:data:`NAME_PATTERN`).
        seq: frame number, 0 at reset.
        stamp: plant clock at the end of the period [s], >= 0.
        positions: (8,) joint angles [rad], joint order.
        rates: (8,) joint rates [rad/s], joint order.
        flags: any value with the three (8,) bool fields of :class:`DriverFlags`.
    """

    vehicle: str
    seq: int
    stamp: float
    positions: NDArray[np.float64]
    rates: NDArray[np.float64]
    flags: DriverFlags


class GroundTruth(NamedTuple):
    """The plant's truth (the fields of :class:`pcv_sim.plant.PlantTruth` that go on the wire).

    Attributes:
        vehicle: vehicle id.
        seq: seq of the encoder frame with the same stamp.
        stamp: plant clock [s].
        pose: (3,) (x, y, psi) of L in W [m, m, rad].
        twist: (3,) body twist (vx, vy, wz) in L [m/s, m/s, rad/s].
        contact_slip: (4, 2) contact slip velocity (longitudinal, lateral) per wheel
            in the caster heading frame [m/s].
        mu: (4,) friction coefficient per wheel [-], >= 0.
    """

    vehicle: str
    seq: int
    stamp: float
    pose: NDArray[np.float64]
    twist: NDArray[np.float64]
    contact_slip: NDArray[np.float64]
    mu: NDArray[np.float64]


class TorqueCommand(NamedTuple):
    """The torques answering one encoder frame.

    Attributes:
        vehicle: vehicle id the command is meant for.
        frame_seq: seq of the answered frame.
        frame_stamp: stamp of the answered frame [s].
        torques: (8,) motor torques [N m], joint order.
        mode: controller mode (:class:`~allocator.control.modes.ControllerMode`).
        status: allocation status (:class:`~allocator.allocation.result.AllocationStatus`).
        fallback_reason: ``Allocation.detail``; empty unless the status is a fallback.
    """

    vehicle: str
    frame_seq: int
    frame_stamp: float
    torques: NDArray[np.float64]
    mode: ControllerMode
    status: AllocationStatus
    fallback_reason: str = ""

    @classmethod
    def from_period(
        cls,
        vehicle: str,
        frame_seq: int,
        frame_stamp: float,
        mode: ControllerMode,
        period: PeriodOutput,
    ) -> TorqueCommand:
        """The command of a :class:`~allocator.control.controller.PeriodOutput`."""
        allocation = period.allocation
        return cls(
            vehicle,
            frame_seq,
            frame_stamp,
            period.torques,
            ControllerMode(mode),
            allocation.status,
            allocation.detail,
        )


class TrajectoryUpdate(NamedTuple):
    """A new trajectory, or segments to chain after the current one.

    Attributes:
        action: a :class:`TrajectoryAction` (or its name, ``"replace"`` or ``"append"``).
        segments: :mod:`allocator.control.trajectory` segments, at least one.
        start_pose: (3,) start pose (x, y, psi) in W [m, m, rad]; required to replace.
        start_stamp: plant clock at which the trajectory's t = 0 [s]; None: the next
            frame's stamp. Both are ignored when appending.
    """

    action: TrajectoryAction
    segments: tuple
    start_pose: NDArray[np.float64] | None = None
    start_stamp: float | None = None

    @classmethod
    def from_trajectory(
        cls, trajectory: Trajectory, start_stamp: float | None = None
    ) -> TrajectoryUpdate:
        """An update that replaces the current trajectory with ``trajectory``."""
        return cls(
            TrajectoryAction.REPLACE, tuple(trajectory.segments), trajectory.start_pose, start_stamp
        )

    def apply(self, current: Trajectory | None) -> Trajectory:
        """The trajectory to follow after this update.

        Raises:
            InputError: an append with no current trajectory.
        """
        if self.action == TrajectoryAction.REPLACE:
            if self.start_pose is None:
                raise InputError("start_pose", "required to replace the trajectory")
            return Trajectory(list(self.segments), self.start_pose)
        if current is None:
            raise InputError("current", "no trajectory to append to: replace first")
        return Trajectory(
            [*current.segments, *self.segments],
            current.start_pose,
            current.blend,
            current.stop_ramp,
        )


class PeriodTimings(NamedTuple):
    """Wall-clock timings of one period on the allocator's monotonic clock [s].

    Attributes:
        compute: the controller step (estimator, law, allocation).
        latency: from the frame's receipt to the command's publication.
        frame_interval: between this frame's receipt and the previous one's.
    """

    compute: float = 0.0
    latency: float = 0.0
    frame_interval: float = 0.0


class AllocatorState(NamedTuple):
    """The allocator's view of one period (sent in an :class:`AllocatorStates`).

    Attributes:
        vehicle, frame_seq, frame_stamp: as in :class:`TorqueCommand`.
        mode: controller mode in effect; solver: QP backend in effect.
        pose: (3,) estimated pose in W; twist: (3,) estimated body twist in L.
        slip: (8,) slip ratios [-]; subset: (8,) bool joints used; consensus: bool.
        pose_error: (3,) desired minus estimated pose in W [m, m, rad].
        tracking_error: E(t) from the true pose [m], None when truth is unknown.
        status, fallback_reason, iterations, solve_time [s], residual: of the allocation.
        timings: :class:`PeriodTimings`.
        mu_estimate: (4,) estimated friction coefficient per wheel [-], None when the
            period has none.
    """

    vehicle: str
    frame_seq: int
    frame_stamp: float
    mode: ControllerMode
    solver: str
    pose: NDArray[np.float64]
    twist: NDArray[np.float64]
    slip: NDArray[np.float64]
    subset: NDArray[np.bool_]
    consensus: bool
    pose_error: NDArray[np.float64]
    tracking_error: float | None
    status: AllocationStatus
    fallback_reason: str
    iterations: int
    solve_time: float
    residual: float
    timings: PeriodTimings
    mu_estimate: NDArray[np.float64] | None = None

    @classmethod
    def from_period(
        cls,
        vehicle: str,
        frame_seq: int,
        frame_stamp: float,
        mode: ControllerMode,
        solver: str,
        period: PeriodOutput,
        timings: PeriodTimings | None = None,
        tracking_error: float | None = None,
    ) -> AllocatorState:
        """The state of a :class:`~allocator.control.controller.PeriodOutput`."""
        estimate, allocation = period.estimate, period.allocation
        return cls(
            vehicle,
            frame_seq,
            frame_stamp,
            ControllerMode(mode),
            solver,
            period.pose,
            period.twist,
            estimate.slip,
            estimate.subset,
            estimate.consensus,
            period.control.pose_error,
            tracking_error,
            allocation.status,
            allocation.detail,
            allocation.iterations,
            allocation.solve_time,
            allocation.residual,
            timings or PeriodTimings(),
            None if period.friction is None else period.friction.mu,
        )


class AllocatorStates(NamedTuple):
    """The allocator's states of consecutive answered frames, oldest first, all of one
    vehicle (``pcv/<vehicle>/state``: one message per ``[service] state_batch``
    answered frames, docs/messages.md).

    Attributes:
        states: 1 .. :data:`MAX_STATES` :class:`AllocatorState` values.
    """

    states: tuple[AllocatorState, ...]


class ModeRequest(NamedTuple):
    """A run-time change of settings; None keeps the current one (all None: a query)."""

    mode: ControllerMode | None = None
    solver: str | None = None
    gains: Gains | None = None


class ModeReply(NamedTuple):
    """The answer to a :class:`ModeRequest`: applied or not, and the settings in effect."""

    accepted: bool
    reason: str
    mode: ControllerMode
    solver: str
    gains: Gains
