"""The plant node's collection of the allocator's states (sim/plant_node.py), without a
network: the states a lockstep run recorded are read off its queue."""

import logging
import queue
import threading
import time
import types

from allocator import wire
from allocator.service.health import Health
from sim.plant_node import PlantNode
from tests.wire.test_messages import SAMPLES


def _node_with_states(states: list[bytes]) -> PlantNode:
    """A PlantNode whose state queue holds ``states`` (the rest of the node unused)."""
    node = PlantNode.__new__(PlantNode)
    node.vehicle_id = SAMPLES["allocator_state"].vehicle
    node.health = Health("plant", node.vehicle_id, logging.getLogger("pcv.plant"))
    node._states = queue.Queue()
    for payload in states:
        node._states.put(
            types.SimpleNamespace(
                payload=types.SimpleNamespace(to_bytes=lambda payload=payload: payload)
            )
        )
    return node


def test_a_long_runs_backlog_of_states_is_collected_whole():
    """Regression (issue 14): a 100 s run failed with "83056 allocator state(s) missing"
    although all were queued: each state re-checked every seq from 0 (O(N^2)) under one
    fixed deadline for the whole backlog. 50,000 queued states (50 s at 1 kHz) in order,
    with a deadline that only has to cover the gap between two states."""
    count = 50_000
    state = SAMPLES["allocator_state"]
    payloads = [wire.encode("allocator_state", state._replace(frame_seq=k)) for k in range(count)]
    node = _node_with_states(payloads)
    got = node.states(count, threading.Event(), timeout=5.0)
    assert sorted(got) == list(range(count))


def test_states_stop_waiting_when_none_arrive_for_the_timeout():
    node = _node_with_states(
        [wire.encode("allocator_state", SAMPLES["allocator_state"]._replace(frame_seq=0))]
    )
    got = node.states(3, threading.Event(), timeout=0.3)
    assert sorted(got) == [0]  # frames 1 and 2 never came: the caller reports them missing


def _node_with_commands(frame_seqs: list[int]) -> PlantNode:
    """A PlantNode whose command queue holds commands answering ``frame_seqs``."""
    node = PlantNode.__new__(PlantNode)
    command = SAMPLES["torque_command"]
    node.vehicle_id = command.vehicle
    node.health = Health("plant", node.vehicle_id, logging.getLogger("pcv.plant"))
    node._commands = queue.Queue()
    for seq in frame_seqs:
        payload = wire.encode("torque_command", command._replace(frame_seq=seq))
        node._commands.put(
            types.SimpleNamespace(
                payload=types.SimpleNamespace(to_bytes=lambda payload=payload: payload)
            )
        )
    return node


def test_realtime_takes_the_answer_to_the_current_frame_without_waiting_for_the_boundary():
    """The realtime clock steps as soon as the command answering the frame just published
    arrives (none can be newer): what follows it stays queued for the next period, and
    the boundary (a minute away here) is not waited for."""
    node = _node_with_commands([4, 5, 2])
    command = node._newest_command(5, 3, time.monotonic() + 60.0)
    assert command is not None and command.frame_seq == 5
    assert node._commands.qsize() == 1  # the stale one, read next period
    assert node.health.named_counts() == {}


def test_realtime_keeps_the_newest_command_and_rejects_stale_ones_up_to_the_boundary():
    node = _node_with_commands([4, 2, 3])
    command = node._newest_command(5, 1, time.monotonic() - 1.0)  # late: queued ones only
    assert command is not None and command.frame_seq == 4
    assert node._commands.qsize() == 0
    assert node.health.named_counts() == {"torques: stale or future frame_seq": 2}  # 2, 3
