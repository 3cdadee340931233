"""The compiled fast path of the two per-period message kinds of each node: an
``EncoderFrame`` (plant -> allocator) and a ``TorqueCommand`` (allocator -> plant)
read from and written to their bytes in one C++ call (``allocator._core``,
``src/core/wire_codec.cpp``); and the writer of the allocator's per-period
``AllocatorState`` (the node encodes one per answered frame for its state stream).

It takes only the canonical layout (the fields in field-number order, each once, as
protobuf writes them; nothing unknown; every value valid by the reader's rules; a
command without a fallback reason; a state with a fallback reason of at most 256
UTF-8 bytes) and returns None for anything else, whereupon
:func:`~allocator.wire.codec.decode` and :func:`~allocator.wire.codec.encode` take
protobuf's codec, the reference: every payload gets the verdict, value and error text
it had before; the canonical valid ones get the same values faster (warm, about 1-2 us
per call against 8-14 us; tests/wire/test_fast_codec.py and
tests/wire/test_fast_state.py hold the two byte for byte).

:data:`FAST_DECODE` and :data:`FAST_ENCODE` map a kind to its function.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from allocator import _core
from allocator.control.modes import CONTROLLER_MODES
from allocator.validation import NAME_PATTERN
from allocator.wire.fields import _STATUS
from allocator.wire.kinds import MessageKind
from allocator.wire.values import (
    MAX_STAMP,
    SCHEMA_VERSION,
    SUPPORTED_VERSIONS,
    AllocatorState,
    DriverFlags,
    EncoderFrame,
    PeriodTimings,
    TorqueCommand,
)

# the C++ side checks names as this pattern and reads and writes this version
assert NAME_PATTERN.pattern == r"[A-Za-z0-9_.-]{1,64}", "src/core/wire_codec.cpp is_name"
assert SCHEMA_VERSION in SUPPORTED_VERSIONS
assert sorted(_STATUS.from_proto) == list(range(1, len(_STATUS.from_proto) + 1))
# the C++ side reads an AllocatorState's and its PeriodTimings' items by position
assert AllocatorState._fields == (
    *("vehicle", "frame_seq", "frame_stamp", "mode", "solver", "pose", "twist", "slip"),
    *("subset", "consensus", "pose_error", "tracking_error", "status", "fallback_reason"),
    *("iterations", "solve_time", "residual", "timings", "mu_estimate"),
), "src/core/wire_codec.cpp encode_allocator_state"
assert PeriodTimings._fields == ("compute", "latency", "frame_interval")

_core.register_wire(
    EncoderFrame,
    DriverFlags,
    TorqueCommand,
    AllocatorState,
    PeriodTimings,
    CONTROLLER_MODES,
    tuple(member for _, member in sorted(_STATUS.from_proto.items())),  # proto numbers 1, 2, ...
    SCHEMA_VERSION,
    MAX_STAMP,
)

#: kind -> ``payload -> value | None`` (None: not the canonical valid layout)
FAST_DECODE: dict[MessageKind, Callable[[Any], Any]] = {
    MessageKind.ENCODER_FRAME: _core.decode_encoder_frame,
    MessageKind.TORQUE_COMMAND: _core.decode_torque_command,
}
#: kind -> ``value -> payload | None`` (None: not a value the fast path writes)
FAST_ENCODE: dict[MessageKind, Callable[[Any], bytes | None]] = {
    MessageKind.ENCODER_FRAME: _core.encode_encoder_frame,
    MessageKind.TORQUE_COMMAND: _core.encode_torque_command,
    MessageKind.ALLOCATOR_STATE: _core.encode_allocator_state,
}
