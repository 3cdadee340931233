"""The state stream's message, ``AllocatorStates`` (docs/messages.md): the allocator node
encodes each period's state as it answers and sends several in one message
(``wire.join_states``), byte for byte what ``encode("allocator_states", ...)`` writes;
a reader gets every state back in order; a malformed batch is rejected with one line
naming the state and the field."""

import numpy as np
import pytest

from allocator import wire
from allocator.errors import MessageError
from allocator.wire import MAX_STATES, AllocatorStates, decode, encode, join_states
from pcv_proto import pcv_pb2 as pb
from tests.wire.test_messages import SAMPLES, assert_same

STATE = SAMPLES["allocator_state"]


def states(count: int, vehicle: str = "pcv-1") -> tuple[wire.AllocatorState, ...]:
    """``count`` states of consecutive frames, each a little different."""
    return tuple(
        STATE._replace(
            vehicle=vehicle,
            frame_seq=STATE.frame_seq + k,
            frame_stamp=STATE.frame_stamp + 1e-3 * k,
            slip=STATE.slip + k,
            tracking_error=None if k % 3 else 0.01 * k,
        )
        for k in range(count)
    )


@pytest.mark.parametrize("count", [1, 2, 10, MAX_STATES])
def test_joined_states_are_the_batch_encode_writes_and_decode_in_order(count):
    batch = AllocatorStates(states(count))
    joined = join_states([encode("allocator_state", state) for state in batch.states])
    assert joined == encode("allocator_states", batch)
    decoded = decode("allocator_states", joined)
    assert [s.frame_seq for s in decoded.states] == [s.frame_seq for s in batch.states]
    assert_same(decoded, batch)


def test_each_state_of_a_batch_is_the_bytes_of_its_own_message():
    # what the live recorder writes per state (allocator/recording/live.py)
    batch = states(3)
    message = pb.AllocatorStates.FromString(
        join_states([encode("allocator_state", state) for state in batch])
    )
    assert [item.SerializeToString() for item in message.states] == [
        encode("allocator_state", state) for state in batch
    ]


def test_join_states_refuses_no_state_and_too_many():
    one = encode("allocator_state", STATE)
    with pytest.raises(MessageError, match=r"^allocator_states: states: missing$"):
        join_states([])
    with pytest.raises(
        MessageError, match=rf"^allocator_states: states: must have at most {MAX_STATES} states"
    ):
        join_states([one] * (MAX_STATES + 1))


@pytest.mark.parametrize(
    "value, reason",
    [
        (AllocatorStates(()), "allocator_states: states: missing"),
        (
            AllocatorStates((STATE, STATE._replace(solve_time=-1.0))),
            "allocator_states: states[1].solve_time: must be >= 0.0. Got: -1.0",
        ),
        (
            AllocatorStates((STATE, STATE._replace(slip=np.zeros(7)))),
            "allocator_states: states[1].slip: must have 8 values. Got: 7",
        ),
        (
            AllocatorStates((STATE, *states(1, "pcv-2"))),
            "allocator_states: states[1].vehicle: must be 'pcv-1', the batch's. Got: 'pcv-2'",
        ),
    ],
)
def test_a_writer_cannot_send_a_malformed_batch(value, reason):
    with pytest.raises(MessageError) as caught:
        encode("allocator_states", value)
    assert str(caught.value) == reason and "\n" not in reason


def test_a_single_state_is_not_a_batch_and_a_batch_not_a_state():
    # the state key's message changed (docs/messages.md): a reader of either kind
    # refuses the other with one line instead of misreading it
    single = encode("allocator_state", STATE)
    batch = join_states([single])
    for kind, payload in (("allocator_states", single), ("allocator_state", batch)):
        with pytest.raises(MessageError) as caught:
            decode(kind, payload)
        assert str(caught.value).startswith(f"{kind}: ") and "\n" not in str(caught.value)
