from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class AllocationStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ALLOCATION_STATUS_UNSPECIFIED: _ClassVar[AllocationStatus]
    ALLOCATION_STATUS_OPTIMAL: _ClassVar[AllocationStatus]
    ALLOCATION_STATUS_OK: _ClassVar[AllocationStatus]
    ALLOCATION_STATUS_SATURATED: _ClassVar[AllocationStatus]
    ALLOCATION_STATUS_FALLBACK_INFEASIBLE: _ClassVar[AllocationStatus]
    ALLOCATION_STATUS_FALLBACK_SOLVER_ERROR: _ClassVar[AllocationStatus]
    ALLOCATION_STATUS_FALLBACK_OVERRUN: _ClassVar[AllocationStatus]

class TrajectoryAction(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TRAJECTORY_ACTION_UNSPECIFIED: _ClassVar[TrajectoryAction]
    TRAJECTORY_ACTION_REPLACE: _ClassVar[TrajectoryAction]
    TRAJECTORY_ACTION_APPEND: _ClassVar[TrajectoryAction]

class Turn(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TURN_UNSPECIFIED: _ClassVar[Turn]
    TURN_LEFT: _ClassVar[Turn]
    TURN_RIGHT: _ClassVar[Turn]
ALLOCATION_STATUS_UNSPECIFIED: AllocationStatus
ALLOCATION_STATUS_OPTIMAL: AllocationStatus
ALLOCATION_STATUS_OK: AllocationStatus
ALLOCATION_STATUS_SATURATED: AllocationStatus
ALLOCATION_STATUS_FALLBACK_INFEASIBLE: AllocationStatus
ALLOCATION_STATUS_FALLBACK_SOLVER_ERROR: AllocationStatus
ALLOCATION_STATUS_FALLBACK_OVERRUN: AllocationStatus
TRAJECTORY_ACTION_UNSPECIFIED: TrajectoryAction
TRAJECTORY_ACTION_REPLACE: TrajectoryAction
TRAJECTORY_ACTION_APPEND: TrajectoryAction
TURN_UNSPECIFIED: Turn
TURN_LEFT: Turn
TURN_RIGHT: Turn

class Pose2D(_message.Message):
    __slots__ = ("x", "y", "psi")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    PSI_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    psi: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., psi: _Optional[float] = ...) -> None: ...

class Twist2D(_message.Message):
    __slots__ = ("vx", "vy", "wz")
    VX_FIELD_NUMBER: _ClassVar[int]
    VY_FIELD_NUMBER: _ClassVar[int]
    WZ_FIELD_NUMBER: _ClassVar[int]
    vx: float
    vy: float
    wz: float
    def __init__(self, vx: _Optional[float] = ..., vy: _Optional[float] = ..., wz: _Optional[float] = ...) -> None: ...

class Gains(_message.Message):
    __slots__ = ("kp", "kd")
    KP_FIELD_NUMBER: _ClassVar[int]
    KD_FIELD_NUMBER: _ClassVar[int]
    kp: _containers.RepeatedScalarFieldContainer[float]
    kd: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, kp: _Optional[_Iterable[float]] = ..., kd: _Optional[_Iterable[float]] = ...) -> None: ...

class DriverFlags(_message.Message):
    __slots__ = ("saturated", "back_emf_limited", "watchdog_tripped")
    SATURATED_FIELD_NUMBER: _ClassVar[int]
    BACK_EMF_LIMITED_FIELD_NUMBER: _ClassVar[int]
    WATCHDOG_TRIPPED_FIELD_NUMBER: _ClassVar[int]
    saturated: _containers.RepeatedScalarFieldContainer[bool]
    back_emf_limited: _containers.RepeatedScalarFieldContainer[bool]
    watchdog_tripped: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, saturated: _Optional[_Iterable[bool]] = ..., back_emf_limited: _Optional[_Iterable[bool]] = ..., watchdog_tripped: _Optional[_Iterable[bool]] = ...) -> None: ...

class EncoderFrame(_message.Message):
    __slots__ = ("vehicle", "seq", "stamp", "positions", "rates", "flags", "schema_version")
    VEHICLE_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    STAMP_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    RATES_FIELD_NUMBER: _ClassVar[int]
    FLAGS_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    vehicle: str
    seq: int
    stamp: float
    positions: _containers.RepeatedScalarFieldContainer[float]
    rates: _containers.RepeatedScalarFieldContainer[float]
    flags: DriverFlags
    schema_version: int
    def __init__(self, vehicle: _Optional[str] = ..., seq: _Optional[int] = ..., stamp: _Optional[float] = ..., positions: _Optional[_Iterable[float]] = ..., rates: _Optional[_Iterable[float]] = ..., flags: _Optional[_Union[DriverFlags, _Mapping]] = ..., schema_version: _Optional[int] = ...) -> None: ...

class GroundTruth(_message.Message):
    __slots__ = ("vehicle", "seq", "stamp", "pose_in_world", "twist_in_body", "contact_slip_longitudinal", "contact_slip_lateral", "mu", "schema_version")
    VEHICLE_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    STAMP_FIELD_NUMBER: _ClassVar[int]
    POSE_IN_WORLD_FIELD_NUMBER: _ClassVar[int]
    TWIST_IN_BODY_FIELD_NUMBER: _ClassVar[int]
    CONTACT_SLIP_LONGITUDINAL_FIELD_NUMBER: _ClassVar[int]
    CONTACT_SLIP_LATERAL_FIELD_NUMBER: _ClassVar[int]
    MU_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    vehicle: str
    seq: int
    stamp: float
    pose_in_world: Pose2D
    twist_in_body: Twist2D
    contact_slip_longitudinal: _containers.RepeatedScalarFieldContainer[float]
    contact_slip_lateral: _containers.RepeatedScalarFieldContainer[float]
    mu: _containers.RepeatedScalarFieldContainer[float]
    schema_version: int
    def __init__(self, vehicle: _Optional[str] = ..., seq: _Optional[int] = ..., stamp: _Optional[float] = ..., pose_in_world: _Optional[_Union[Pose2D, _Mapping]] = ..., twist_in_body: _Optional[_Union[Twist2D, _Mapping]] = ..., contact_slip_longitudinal: _Optional[_Iterable[float]] = ..., contact_slip_lateral: _Optional[_Iterable[float]] = ..., mu: _Optional[_Iterable[float]] = ..., schema_version: _Optional[int] = ...) -> None: ...

class TorqueCommand(_message.Message):
    __slots__ = ("vehicle", "frame_seq", "frame_stamp", "torques", "mode", "status", "fallback_reason", "schema_version")
    VEHICLE_FIELD_NUMBER: _ClassVar[int]
    FRAME_SEQ_FIELD_NUMBER: _ClassVar[int]
    FRAME_STAMP_FIELD_NUMBER: _ClassVar[int]
    TORQUES_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    FALLBACK_REASON_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    vehicle: str
    frame_seq: int
    frame_stamp: float
    torques: _containers.RepeatedScalarFieldContainer[float]
    mode: str
    status: AllocationStatus
    fallback_reason: str
    schema_version: int
    def __init__(self, vehicle: _Optional[str] = ..., frame_seq: _Optional[int] = ..., frame_stamp: _Optional[float] = ..., torques: _Optional[_Iterable[float]] = ..., mode: _Optional[str] = ..., status: _Optional[_Union[AllocationStatus, str]] = ..., fallback_reason: _Optional[str] = ..., schema_version: _Optional[int] = ...) -> None: ...

class LineSegment(_message.Message):
    __slots__ = ("duration", "speed", "direction", "ramp")
    DURATION_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    RAMP_FIELD_NUMBER: _ClassVar[int]
    duration: float
    speed: float
    direction: float
    ramp: float
    def __init__(self, duration: _Optional[float] = ..., speed: _Optional[float] = ..., direction: _Optional[float] = ..., ramp: _Optional[float] = ...) -> None: ...

class SineSegment(_message.Message):
    __slots__ = ("duration", "speed", "amplitude", "wavelength", "direction", "ramp")
    DURATION_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    AMPLITUDE_FIELD_NUMBER: _ClassVar[int]
    WAVELENGTH_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    RAMP_FIELD_NUMBER: _ClassVar[int]
    duration: float
    speed: float
    amplitude: float
    wavelength: float
    direction: float
    ramp: float
    def __init__(self, duration: _Optional[float] = ..., speed: _Optional[float] = ..., amplitude: _Optional[float] = ..., wavelength: _Optional[float] = ..., direction: _Optional[float] = ..., ramp: _Optional[float] = ...) -> None: ...

class CircleSegment(_message.Message):
    __slots__ = ("duration", "speed", "radius", "direction", "turn", "ramp")
    DURATION_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    RADIUS_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    TURN_FIELD_NUMBER: _ClassVar[int]
    RAMP_FIELD_NUMBER: _ClassVar[int]
    duration: float
    speed: float
    radius: float
    direction: float
    turn: Turn
    ramp: float
    def __init__(self, duration: _Optional[float] = ..., speed: _Optional[float] = ..., radius: _Optional[float] = ..., direction: _Optional[float] = ..., turn: _Optional[_Union[Turn, str]] = ..., ramp: _Optional[float] = ...) -> None: ...

class WaypointsSegment(_message.Message):
    __slots__ = ("times", "x", "y")
    TIMES_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    times: _containers.RepeatedScalarFieldContainer[float]
    x: _containers.RepeatedScalarFieldContainer[float]
    y: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, times: _Optional[_Iterable[float]] = ..., x: _Optional[_Iterable[float]] = ..., y: _Optional[_Iterable[float]] = ...) -> None: ...

class HoldSegment(_message.Message):
    __slots__ = ("duration",)
    DURATION_FIELD_NUMBER: _ClassVar[int]
    duration: float
    def __init__(self, duration: _Optional[float] = ...) -> None: ...

class YawRateHeading(_message.Message):
    __slots__ = ("rate", "ramp")
    RATE_FIELD_NUMBER: _ClassVar[int]
    RAMP_FIELD_NUMBER: _ClassVar[int]
    rate: float
    ramp: float
    def __init__(self, rate: _Optional[float] = ..., ramp: _Optional[float] = ...) -> None: ...

class HeadingWaypoints(_message.Message):
    __slots__ = ("times", "headings")
    TIMES_FIELD_NUMBER: _ClassVar[int]
    HEADINGS_FIELD_NUMBER: _ClassVar[int]
    times: _containers.RepeatedScalarFieldContainer[float]
    headings: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, times: _Optional[_Iterable[float]] = ..., headings: _Optional[_Iterable[float]] = ...) -> None: ...

class TangentHeading(_message.Message):
    __slots__ = ("offset",)
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    offset: float
    def __init__(self, offset: _Optional[float] = ...) -> None: ...

class HeadingProfile(_message.Message):
    __slots__ = ("rate", "waypoints", "tangent")
    RATE_FIELD_NUMBER: _ClassVar[int]
    WAYPOINTS_FIELD_NUMBER: _ClassVar[int]
    TANGENT_FIELD_NUMBER: _ClassVar[int]
    rate: YawRateHeading
    waypoints: HeadingWaypoints
    tangent: TangentHeading
    def __init__(self, rate: _Optional[_Union[YawRateHeading, _Mapping]] = ..., waypoints: _Optional[_Union[HeadingWaypoints, _Mapping]] = ..., tangent: _Optional[_Union[TangentHeading, _Mapping]] = ...) -> None: ...

class Segment(_message.Message):
    __slots__ = ("line", "sine", "circle", "waypoints", "hold", "heading")
    LINE_FIELD_NUMBER: _ClassVar[int]
    SINE_FIELD_NUMBER: _ClassVar[int]
    CIRCLE_FIELD_NUMBER: _ClassVar[int]
    WAYPOINTS_FIELD_NUMBER: _ClassVar[int]
    HOLD_FIELD_NUMBER: _ClassVar[int]
    HEADING_FIELD_NUMBER: _ClassVar[int]
    line: LineSegment
    sine: SineSegment
    circle: CircleSegment
    waypoints: WaypointsSegment
    hold: HoldSegment
    heading: HeadingProfile
    def __init__(self, line: _Optional[_Union[LineSegment, _Mapping]] = ..., sine: _Optional[_Union[SineSegment, _Mapping]] = ..., circle: _Optional[_Union[CircleSegment, _Mapping]] = ..., waypoints: _Optional[_Union[WaypointsSegment, _Mapping]] = ..., hold: _Optional[_Union[HoldSegment, _Mapping]] = ..., heading: _Optional[_Union[HeadingProfile, _Mapping]] = ...) -> None: ...

class Trajectory(_message.Message):
    __slots__ = ("action", "segments", "start_pose_in_world", "start_stamp", "schema_version")
    ACTION_FIELD_NUMBER: _ClassVar[int]
    SEGMENTS_FIELD_NUMBER: _ClassVar[int]
    START_POSE_IN_WORLD_FIELD_NUMBER: _ClassVar[int]
    START_STAMP_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    action: TrajectoryAction
    segments: _containers.RepeatedCompositeFieldContainer[Segment]
    start_pose_in_world: Pose2D
    start_stamp: float
    schema_version: int
    def __init__(self, action: _Optional[_Union[TrajectoryAction, str]] = ..., segments: _Optional[_Iterable[_Union[Segment, _Mapping]]] = ..., start_pose_in_world: _Optional[_Union[Pose2D, _Mapping]] = ..., start_stamp: _Optional[float] = ..., schema_version: _Optional[int] = ...) -> None: ...

class PeriodTimings(_message.Message):
    __slots__ = ("compute", "latency", "frame_interval")
    COMPUTE_FIELD_NUMBER: _ClassVar[int]
    LATENCY_FIELD_NUMBER: _ClassVar[int]
    FRAME_INTERVAL_FIELD_NUMBER: _ClassVar[int]
    compute: float
    latency: float
    frame_interval: float
    def __init__(self, compute: _Optional[float] = ..., latency: _Optional[float] = ..., frame_interval: _Optional[float] = ...) -> None: ...

class AllocatorState(_message.Message):
    __slots__ = ("vehicle", "frame_seq", "frame_stamp", "mode", "solver", "estimated_pose_in_world", "estimated_twist_in_body", "slip", "subset", "consensus", "pose_error_in_world", "tracking_error", "status", "fallback_reason", "iterations", "solve_time", "residual", "timings", "mu_estimate", "schema_version")
    VEHICLE_FIELD_NUMBER: _ClassVar[int]
    FRAME_SEQ_FIELD_NUMBER: _ClassVar[int]
    FRAME_STAMP_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    ESTIMATED_POSE_IN_WORLD_FIELD_NUMBER: _ClassVar[int]
    ESTIMATED_TWIST_IN_BODY_FIELD_NUMBER: _ClassVar[int]
    SLIP_FIELD_NUMBER: _ClassVar[int]
    SUBSET_FIELD_NUMBER: _ClassVar[int]
    CONSENSUS_FIELD_NUMBER: _ClassVar[int]
    POSE_ERROR_IN_WORLD_FIELD_NUMBER: _ClassVar[int]
    TRACKING_ERROR_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    FALLBACK_REASON_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    MU_ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    vehicle: str
    frame_seq: int
    frame_stamp: float
    mode: str
    solver: str
    estimated_pose_in_world: Pose2D
    estimated_twist_in_body: Twist2D
    slip: _containers.RepeatedScalarFieldContainer[float]
    subset: _containers.RepeatedScalarFieldContainer[bool]
    consensus: bool
    pose_error_in_world: Pose2D
    tracking_error: float
    status: AllocationStatus
    fallback_reason: str
    iterations: int
    solve_time: float
    residual: float
    timings: PeriodTimings
    mu_estimate: _containers.RepeatedScalarFieldContainer[float]
    schema_version: int
    def __init__(self, vehicle: _Optional[str] = ..., frame_seq: _Optional[int] = ..., frame_stamp: _Optional[float] = ..., mode: _Optional[str] = ..., solver: _Optional[str] = ..., estimated_pose_in_world: _Optional[_Union[Pose2D, _Mapping]] = ..., estimated_twist_in_body: _Optional[_Union[Twist2D, _Mapping]] = ..., slip: _Optional[_Iterable[float]] = ..., subset: _Optional[_Iterable[bool]] = ..., consensus: _Optional[bool] = ..., pose_error_in_world: _Optional[_Union[Pose2D, _Mapping]] = ..., tracking_error: _Optional[float] = ..., status: _Optional[_Union[AllocationStatus, str]] = ..., fallback_reason: _Optional[str] = ..., iterations: _Optional[int] = ..., solve_time: _Optional[float] = ..., residual: _Optional[float] = ..., timings: _Optional[_Union[PeriodTimings, _Mapping]] = ..., mu_estimate: _Optional[_Iterable[float]] = ..., schema_version: _Optional[int] = ...) -> None: ...

class AllocatorStates(_message.Message):
    __slots__ = ("states", "schema_version")
    STATES_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    states: _containers.RepeatedCompositeFieldContainer[AllocatorState]
    schema_version: int
    def __init__(self, states: _Optional[_Iterable[_Union[AllocatorState, _Mapping]]] = ..., schema_version: _Optional[int] = ...) -> None: ...

class ModeRequest(_message.Message):
    __slots__ = ("mode", "solver", "gains", "schema_version")
    MODE_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    GAINS_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    mode: str
    solver: str
    gains: Gains
    schema_version: int
    def __init__(self, mode: _Optional[str] = ..., solver: _Optional[str] = ..., gains: _Optional[_Union[Gains, _Mapping]] = ..., schema_version: _Optional[int] = ...) -> None: ...

class ModeReply(_message.Message):
    __slots__ = ("accepted", "reason", "mode", "solver", "gains", "schema_version")
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    GAINS_FIELD_NUMBER: _ClassVar[int]
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    accepted: bool
    reason: str
    mode: str
    solver: str
    gains: Gains
    schema_version: int
    def __init__(self, accepted: _Optional[bool] = ..., reason: _Optional[str] = ..., mode: _Optional[str] = ..., solver: _Optional[str] = ..., gains: _Optional[_Union[Gains, _Mapping]] = ..., schema_version: _Optional[int] = ...) -> None: ...
