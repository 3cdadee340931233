"""The compiled writer of one allocator state (``_core.encode_allocator_state``,
src/core/wire_codec.cpp; the node encodes one per answered frame) against protobuf's
writer, the reference: on every value it writes, the bytes are protobuf's, and protobuf's
reader gives the state back bit for bit; whatever it declines (None) goes to the
reference, so ``encode`` keeps its bytes, verdicts and error texts."""

import math
from collections import Counter

import numpy as np
import pytest

from allocator import Controller, _core
from allocator.allocation.result import AllocationStatus
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.errors import MessageError
from allocator.wire import (
    AllocatorState,
    AllocatorStates,
    MessageKind,
    PeriodTimings,
    decode,
    encode,
)
from allocator.wire.codec import join_states
from allocator.wire.values import MAX_STAMP
from tests.wire.test_fast_codec import (
    SEQS,
    SPECIAL,
    STAMPS,
    check_declines_or_agrees,
    random_name,
    reference_decode,
    reference_encode,
    same,
)
from tests.wire.test_messages import SAMPLES

STATE = MessageKind.ALLOCATOR_STATE
ITERATIONS = [0, 1, -1, 127, 128, 2**31 - 1, -(2**31)]
NONNEGATIVE = [0.0, -0.0, 5e-324, 1e-310, 1e-6, 1.0, 1.7976931348623157e308]
REASONS = ["", "", "", "infeasible", "solver error: ü ∑ 🚗", "x" * 127, "y" * 128, "é" * 128]


def random_floats(rng: np.random.Generator, size: int) -> np.ndarray:
    """Finite doubles of any sign and scale, with zeros of both signs, subnormals and
    the extremes among them."""
    values = rng.normal(size=size) * 10.0 ** rng.integers(-5, 5)
    for k in rng.choice(size, int(rng.integers(0, size)), replace=False):
        values[k] = rng.choice(SPECIAL)
    return values


def random_nonnegative(rng: np.random.Generator) -> float:
    if rng.random() < 0.4:
        return float(rng.choice(NONNEGATIVE))
    return float(rng.exponential() * 10.0 ** rng.integers(-7, 2))


def random_state(rng: np.random.Generator) -> AllocatorState:
    """A valid state: every field, the optional ones present or absent."""
    return AllocatorState(
        random_name(rng),
        SEQS[int(rng.integers(len(SEQS)))] if rng.random() < 0.5 else int(rng.integers(0, 2**40)),
        float(rng.choice(STAMPS)) if rng.random() < 0.5 else float(rng.uniform(0, MAX_STAMP)),
        CONTROLLER_MODES[int(rng.integers(len(CONTROLLER_MODES)))],
        random_name(rng),
        random_floats(rng, 3),
        random_floats(rng, 3),
        random_floats(rng, 8),
        rng.random(8) < 0.7,
        bool(rng.random() < 0.5),
        random_floats(rng, 3),
        None if rng.random() < 0.4 else random_nonnegative(rng),
        list(AllocationStatus)[int(rng.integers(len(AllocationStatus)))],
        str(rng.choice(REASONS)),
        (
            ITERATIONS[int(rng.integers(len(ITERATIONS)))]
            if rng.random() < 0.5
            else int(rng.integers(-(2**31), 2**31))
        ),
        random_nonnegative(rng),
        random_nonnegative(rng),
        PeriodTimings(*(random_nonnegative(rng) for _ in range(3))),
        (
            None
            if rng.random() < 0.4
            else np.array([random_nonnegative(rng) for _ in range(4)], dtype=np.float64)
        ),
    )


def test_valid_states_byte_for_byte_and_back():
    rng = np.random.default_rng(16)
    seen: Counter[str] = Counter()
    values = []
    for _ in range(2000):
        value = random_state(rng)
        payload = _core.encode_allocator_state(value)
        assert payload is not None, value
        assert payload == reference_encode(STATE, value), value
        assert encode(STATE, value) == payload
        assert same(reference_decode(STATE, payload), value), value
        assert same(decode(STATE, payload), value)
        values.append(value)
        seen.update(
            [
                f"mode {value.mode}",
                f"status {value.status}",
                f"tracking_error {value.tracking_error is None}",
                f"mu_estimate {value.mu_estimate is None}",
                f"reason empty {not value.fallback_reason}",
                f"consensus {value.consensus}",
                f"iterations<0 {value.iterations < 0}",
                f"solve_time zero {value.solve_time == 0.0}",
            ]
        )
    # every mode, status and optional field both ways, as the values above meant
    want = [f"mode {mode}" for mode in ControllerMode] + [
        f"status {status}" for status in AllocationStatus
    ]
    for field in (
        "tracking_error",
        "mu_estimate",
        "reason empty",
        "consensus",
        "iterations<0",
        "solve_time zero",
    ):
        want += [f"{field} True", f"{field} False"]
    assert all(seen[key] >= 20 for key in want), seen
    # the node's batch of such states (one vehicle's) is the message protobuf writes
    batch = tuple(value._replace(vehicle="pcv-1") for value in values[:10])
    joined = join_states([_core.encode_allocator_state(value) for value in batch])
    assert joined == reference_encode(MessageKind.ALLOCATOR_STATES, AllocatorStates(batch))
    assert same(decode(MessageKind.ALLOCATOR_STATES, joined), AllocatorStates(batch))


def test_the_member_values_are_taken_as_the_members():
    """The writers take a mode's or a status's value as well as the member."""
    value = SAMPLES["allocator_state"]
    plain = value._replace(mode=str(value.mode.value), status=str(value.status.value))
    assert type(plain.mode) is str and type(plain.status) is str
    payload = _core.encode_allocator_state(plain)
    assert payload is not None
    assert payload == reference_encode(STATE, plain) == encode(STATE, value)
    assert same(decode(STATE, payload), value)


def test_a_negative_zero_is_written_as_protobuf_writes_it():
    """proto3 leaves a double field out at +0.0 only: -0.0 is written, and read back."""
    zero = SAMPLES["allocator_state"]._replace(
        pose=np.zeros(3),
        solve_time=0.0,
        residual=0.0,
        iterations=0,
        consensus=False,
        fallback_reason="",
        timings=PeriodTimings(),
    )
    negative = zero._replace(pose=np.array([-0.0, 0.0, -0.0]), solve_time=-0.0)
    for value in (zero, negative):
        payload = _core.encode_allocator_state(value)
        assert payload == reference_encode(STATE, value)
        assert same(decode(STATE, payload), value)
    assert (
        len(_core.encode_allocator_state(negative))
        == len(_core.encode_allocator_state(zero)) + 3 * 9 + 1
    )


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
@pytest.mark.parametrize("mode", list(ControllerMode))
def test_every_period_state_of_a_controller_is_written_compiled(vehicle, backend, mode):
    """What the node encodes per answered frame (``AllocatorState.from_period`` of the
    controller's output) is what the compiled writer takes, for either backend."""
    rng = np.random.default_rng(17)
    controller = Controller(vehicle, mode, backend=backend)
    reference = SAMPLES["trajectory"].apply(None).reference
    q = np.zeros(8)
    for k in range(1, 41):
        q[1::2] += rng.normal(scale=0.05, size=4)
        out = controller.step(q, rng.normal(scale=0.2, size=8), 1e-3, reference(k * 1e-3))
        state = AllocatorState.from_period(
            "pcv-1",
            k,
            k * 1e-3,
            mode,
            "daqp",
            out,
            PeriodTimings(2e-5, 3e-5, 1e-3),
            tracking_error=None if k % 2 else 1e-3 * k,
        )
        payload = _core.encode_allocator_state(state)
        assert payload is not None, state
        assert payload == reference_encode(STATE, state)


def test_states_the_fast_path_leaves_to_protobuf():
    """Valid but not written compiled: a fallback reason over 256 UTF-8 bytes, and values
    of other types protobuf's writer takes. The bytes are protobuf's."""
    base = SAMPLES["allocator_state"]
    for value in (
        base._replace(fallback_reason="z" * 257),
        base._replace(fallback_reason="é" * 129),  # 258 bytes
        base._replace(consensus=np.bool_(True)),
        base._replace(consensus=1),
        base._replace(iterations=np.int32(3)),
        base._replace(solve_time=0),
        base._replace(tracking_error=2),
        base._replace(pose=[1.0, 2.0, 3.0]),
        base._replace(slip=np.ones(8, dtype=np.float32)),
        base._replace(subset=np.ones(8, dtype=np.uint8)),
        base._replace(mu_estimate=(0.5, 0.5, 0.5, 0.5)),
    ):
        assert _core.encode_allocator_state(value) is None, value
        assert encode(STATE, value) == reference_encode(STATE, value)
    assert _core.encode_allocator_state(tuple(base)) is None
    assert _core.encode_allocator_state(None) is None
    assert len(encode(STATE, base._replace(fallback_reason="z" * 300))) > 300


def bad_states() -> list[AllocatorState]:
    base = random_state(np.random.default_rng(18))._replace(
        tracking_error=0.01, mu_estimate=np.full(4, 0.6)
    )
    return [
        base._replace(vehicle=""),
        base._replace(vehicle="v" * 65),
        base._replace(vehicle="a b"),
        base._replace(vehicle="é"),
        base._replace(vehicle=None),
        base._replace(frame_seq=-1),
        base._replace(frame_seq=2**64),
        base._replace(frame_seq=1.0),
        base._replace(frame_stamp=-1e-9),
        base._replace(frame_stamp=math.nan),
        base._replace(frame_stamp=MAX_STAMP * 1.0000001),
        base._replace(mode="fast"),
        base._replace(mode=""),
        base._replace(solver=""),
        base._replace(solver="da qp"),
        base._replace(solver="ß"),
        base._replace(pose=np.array([0.0, math.nan, 0.0])),
        base._replace(pose=np.zeros(2)),
        base._replace(pose=np.zeros(4)),
        base._replace(pose=np.zeros((1, 3))),
        base._replace(twist=np.array([math.inf, 0.0, 0.0])),
        base._replace(twist=np.zeros(3, dtype=np.float32)),
        base._replace(slip=np.r_[base.slip[:7], -math.inf]),
        base._replace(slip=base.slip[:7]),
        base._replace(slip=np.tile(base.slip, 2)[::2]),  # not contiguous: taken by protobuf
        base._replace(subset=base.subset[:7]),
        base._replace(subset=np.ones(9, dtype=bool)),
        base._replace(consensus=None),
        base._replace(pose_error=np.array([0.0, 0.0, -math.inf])),
        base._replace(pose_error=None),
        base._replace(tracking_error=-1e-3),
        base._replace(tracking_error=math.nan),
        base._replace(tracking_error=math.inf),
        base._replace(tracking_error="0.1"),
        base._replace(status="unknown"),
        base._replace(status=""),
        base._replace(fallback_reason=None),
        base._replace(fallback_reason="\ud800"),
        base._replace(fallback_reason=b"bytes"),
        base._replace(iterations=2**31),
        base._replace(iterations=-(2**31) - 1),
        base._replace(iterations=2**70),
        base._replace(iterations=True),
        base._replace(iterations=1.5),
        base._replace(solve_time=-1e-12),
        base._replace(solve_time=math.inf),
        base._replace(residual=-0.5),
        base._replace(residual=math.nan),
        base._replace(timings=PeriodTimings(-1e-6, 0.0, 0.0)),
        base._replace(timings=PeriodTimings(0.0, math.nan, 0.0)),
        base._replace(timings=PeriodTimings(0.0, 0.0, math.inf)),
        base._replace(timings=None),
        base._replace(timings=(1e-5, 2e-5, 1e-3)),  # a tuple has no .compute
        base._replace(mu_estimate=np.array([0.5, 0.5, -0.1, 0.5])),
        base._replace(mu_estimate=np.array([0.5, math.nan, 0.5, 0.5])),
        base._replace(mu_estimate=np.full(3, 0.5)),
        base._replace(mu_estimate=np.full(8, 0.5)),
        base._replace(mu_estimate=np.full(4, 0.5, dtype=np.float32)),
        base._replace(mu_estimate=np.array([])),
    ]


@pytest.mark.parametrize("index", range(len(bad_states())))
def test_writer_on_bad_states_declines_or_agrees(index):
    """A state protobuf's writer refuses is declined, and ``encode`` raises its
    MessageError, same text; one it takes is declined or written the same."""
    check_declines_or_agrees(STATE, _core.encode_allocator_state, bad_states()[index])


def test_bad_states_mostly_raise():
    """The list above is mostly values the reference refuses (so the test above tests
    the error path, not only the agreement)."""
    refused = 0
    for value in bad_states():
        try:
            reference_encode(STATE, value)
        except MessageError:
            refused += 1
    assert refused >= len(bad_states()) - 6
