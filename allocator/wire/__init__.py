"""The wire contract in Python: value types (:mod:`.values`) <-> protobuf messages of
``pcv_proto/pcv.proto`` (:mod:`.codec`), and the key expressions (:mod:`.keys`).

    from allocator import wire
    payload = wire.encode(wire.MessageKind.ENCODER_FRAME, frame)

This package imports protobuf, numpy and the allocator core; never Zenoh.
"""

from allocator.wire.codec import KINDS, decode, encode, from_message, join_states, to_message
from allocator.wire.keys import VehicleKeys, vehicle_keys
from allocator.wire.kinds import MessageKind
from allocator.wire.values import (
    MAX_STAMP,
    MAX_STATES,
    NAME_PATTERN,
    SCHEMA_VERSION,
    SUPPORTED_VERSIONS,
    TRAJECTORY_ACTIONS,
    AllocatorState,
    AllocatorStates,
    DriverFlags,
    EncoderFrame,
    GroundTruth,
    ModeReply,
    ModeRequest,
    PeriodTimings,
    TorqueCommand,
    TrajectoryAction,
    TrajectoryUpdate,
)

__all__ = [
    "KINDS",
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
    "MessageKind",
    "ModeReply",
    "ModeRequest",
    "PeriodTimings",
    "TorqueCommand",
    "TrajectoryAction",
    "TrajectoryUpdate",
    "VehicleKeys",
    "decode",
    "encode",
    "from_message",
    "join_states",
    "to_message",
    "vehicle_keys",
]
