"""The plant node's waits without a network (pcv_sim/plant_node.py): the states a lockstep run
recorded read off their queue, the commands off a stand-in for the command inbox."""

import collections
import logging
import threading
import time
import types

import pytest

from allocator import wire
from allocator.errors import NodeNotAnswering
from allocator.service.health import Health
from allocator.service.spin import Spin
from pcv_sim.plant_node import COMMAND_INBOX, COMMAND_SPIN, PlantNode, next_sample
from tests.wire.test_messages import SAMPLES


class _Inbox:
    """A stand-in for the Zenoh FIFO channel's handler: ``try_recv`` only."""

    def __init__(self, samples: list) -> None:
        self.samples = collections.deque(samples)

    def try_recv(self) -> object:
        return self.samples.popleft() if self.samples else None


def _node_with_states(states: list[bytes]) -> PlantNode:
    """A PlantNode that received ``states``, half of them drained by its loop (the rest of
    the node unused)."""
    node = PlantNode.__new__(PlantNode)
    node.vehicle_id = SAMPLES["allocator_state"].vehicle
    node.health = Health("plant", node.vehicle_id, logging.getLogger("pcv.plant"))
    samples = [
        types.SimpleNamespace(
            payload=types.SimpleNamespace(to_bytes=lambda payload=payload: payload)
        )
        for payload in states
    ]
    node._states = _Inbox(samples[len(samples) // 2 :])  # the rest not drained by the loop yet
    node._states_taken = collections.deque(samples[: len(samples) // 2])
    return node


def test_a_long_runs_backlog_of_states_is_collected_whole():
    """Regression (issue 14): a 100 s run failed with "83056 allocator state(s) missing"
    although all were queued: each state re-checked every seq from 0 (O(N^2)) under one
    fixed deadline for the whole backlog. 50,000 queued states (50 s at 1 kHz) in order,
    with a deadline that only has to cover the gap between two states."""
    count = 50_000
    node = _node_with_states(_batches(range(count), 10))
    got = node.states(count, threading.Event(), timeout=5.0)
    assert sorted(got) == list(range(count))


def _batches(seqs, size: int) -> list[bytes]:
    """``AllocatorStates`` payloads of the states of ``seqs``, ``size`` per message (the
    last one partial), as the allocator node sends them."""
    state, seqs = SAMPLES["allocator_state"], list(seqs)
    payloads = [wire.encode("allocator_state", state._replace(frame_seq=k)) for k in seqs]
    return [wire.join_states(payloads[i : i + size]) for i in range(0, len(payloads), size)]


@pytest.mark.parametrize("size", [1, 3, 10])
def test_every_state_of_every_batch_is_recorded_by_its_frame(size):
    node = _node_with_states(_batches(range(25), size))  # 25: a partial last batch but size 1
    got = node.states(25, threading.Event(), timeout=5.0)
    assert list(got) == list(range(25))  # in order
    assert all(state.frame_seq == seq for seq, state in got.items())


def test_a_malformed_or_foreign_batch_is_counted_and_the_others_recorded():
    good = _batches(range(4), 2)
    foreign = wire.join_states(
        [wire.encode("allocator_state", SAMPLES["allocator_state"]._replace(vehicle="pcv-2"))]
    )
    node = _node_with_states([good[0], good[1][:-3], foreign, b"", *_batches([2, 3], 2)])
    got = node.states(4, threading.Event(), timeout=5.0)
    assert sorted(got) == [0, 1, 2, 3]
    assert node.health.rejected() == {"state: bad message": 2, "state: another vehicle": 1}


def test_states_stop_waiting_when_none_arrive_for_the_timeout():
    node = _node_with_states(_batches([0], 10))
    got = node.states(3, threading.Event(), timeout=0.3)
    assert sorted(got) == [0]  # frames 1 and 2 never came: the caller reports them missing


def _node_with_commands(frame_seqs: list[int]) -> PlantNode:
    """A PlantNode whose command inbox holds commands answering ``frame_seqs``."""
    node = PlantNode.__new__(PlantNode)
    command = SAMPLES["torque_command"]
    node.vehicle_id = command.vehicle
    node.health = Health("plant", node.vehicle_id, logging.getLogger("pcv.plant"))
    node.spin = Spin(COMMAND_SPIN)
    payloads = [
        wire.encode("torque_command", command._replace(frame_seq=seq)) for seq in frame_seqs
    ]
    node._commands = _Inbox(
        [
            types.SimpleNamespace(
                payload=types.SimpleNamespace(to_bytes=lambda payload=payload: payload)
            )
            for payload in payloads
        ]
    )
    return node


def test_realtime_takes_the_answer_to_the_current_frame_without_waiting_for_the_boundary():
    """The realtime clock steps as soon as the command answering the frame just published
    arrives (none can be newer): what follows it stays queued for the next period, and
    the boundary (a minute away here) is not waited for."""
    node = _node_with_commands([4, 5, 2])
    command = node._newest_command(5, 3, time.monotonic() + 60.0)
    assert command is not None and command.frame_seq == 5
    assert len(node._commands.samples) == 1  # the stale one, read next period
    assert node.health.named_counts() == {}


def test_realtime_keeps_the_newest_command_and_rejects_stale_ones_up_to_the_boundary():
    node = _node_with_commands([4, 2, 3])
    command = node._newest_command(5, 1, time.monotonic() - 1.0)  # late: queued ones only
    assert command is not None and command.frame_seq == 4
    assert len(node._commands.samples) == 0
    assert node.health.named_counts() == {"torques: stale or future frame_seq": 2}  # 2, 3


class _SlowInbox:
    """An inbox whose one sample shows up at the ``polls``-th poll."""

    def __init__(self, sample: object, polls: int) -> None:
        self.sample, self.polls, self.calls = sample, polls, 0

    def try_recv(self) -> object:
        self.calls += 1
        return self.sample if self.calls == self.polls else None


def test_a_wait_after_its_spin_polls_in_slices_until_the_sample_comes():
    """The FIFO channel has no timed receive: past the spin, the wait sleeps between
    polls, and still returns the sample when it comes."""
    inbox = _SlowInbox("sample", polls=5)
    now = time.monotonic()
    assert next_sample(inbox, now + 60.0, spin_end=now) == "sample"
    assert inbox.calls == 5


def test_a_wait_ends_at_its_deadline_when_nothing_comes():
    inbox = _SlowInbox("sample", polls=0)  # never
    now = time.monotonic()
    assert next_sample(inbox, now + 0.01, spin_end=now + 0.005) is None
    assert time.monotonic() >= now + 0.01
    assert next_sample(inbox, now - 1.0, spin_end=now + 60.0) is None  # past: one poll
    assert inbox.calls >= 3


def test_lockstep_rejects_commands_answering_another_frame_and_times_out():
    node = _node_with_commands([3, 4])
    with pytest.raises(NodeNotAnswering, match="no command answering frame 5 within 0.05 s"):
        node._command_for(5, threading.Event(), 0.05)
    assert node.health.named_counts() == {"torques: answers another frame": 2}


def test_lockstep_returns_the_answer_and_leaves_the_rest_queued():
    node = _node_with_commands([5, 6])
    command = node._command_for(5, threading.Event(), 60.0)
    assert command is not None and command.frame_seq == 5
    assert len(node._commands.samples) == 1


def test_lockstep_wait_returns_none_once_stopped():
    node = _node_with_commands([])
    stop = threading.Event()
    stop.set()
    assert node._command_for(5, stop, 60.0) is None


def test_a_late_period_reads_at_most_one_inbox_of_commands():
    """Past the boundary the period reads what is waiting, bounded by the inbox's size
    even if commands kept coming (here: a stream of stale ones)."""
    node = _node_with_commands([])
    stale = _node_with_commands([2])._commands.samples[0]
    node._commands = types.SimpleNamespace(try_recv=lambda: stale)  # never empty
    assert node._newest_command(5, 3, time.monotonic() - 1.0) is None
    assert node.health.named_counts() == {"torques: stale or future frame_seq": COMMAND_INBOX}
