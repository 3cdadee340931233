"""The message kinds of the wire contract: one per top-level message of
``pcv_proto/pcv.proto`` (the table of :mod:`allocator.wire.codec`)."""

from __future__ import annotations

from enum import StrEnum


class MessageKind(StrEnum):
    """A kind of wire message; the value names it in recordings (the schema of a
    topic) and in error messages (``"encoder_frame: positions: ..."``)."""

    ENCODER_FRAME = "encoder_frame"  #: ``pcv.v1.EncoderFrame``, plant -> allocator
    GROUND_TRUTH = "ground_truth"  #: ``pcv.v1.GroundTruth``, plant -> evaluator
    TORQUE_COMMAND = "torque_command"  #: ``pcv.v1.TorqueCommand``, allocator -> plant
    TRAJECTORY = "trajectory"  #: ``pcv.v1.Trajectory``, client -> allocator
    ALLOCATOR_STATE = "allocator_state"  #: ``pcv.v1.AllocatorState``, one period's (recordings)
    #: ``pcv.v1.AllocatorStates``, allocator -> clients: the states of consecutive periods
    ALLOCATOR_STATES = "allocator_states"
    MODE_REQUEST = "mode_request"  #: ``pcv.v1.ModeRequest``, client -> allocator
    MODE_REPLY = "mode_reply"  #: ``pcv.v1.ModeReply``, allocator -> client
