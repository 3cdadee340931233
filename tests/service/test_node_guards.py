"""The allocator node's last lines of defence (allocator/service/node.py): an internal error
on one input is logged and counted and the node goes on; a torque command that is not
finite or not within the motor limits is replaced by zeros; a glitched frame queued
with good ones does not displace them; what arrives at once beyond the input budget is
counted and dropped, the newest frames taken. The node runs on a real loopback session;
only the failure is injected (a handler method replaced), and the frames that arrived
together are handed to the node as its loop would (``_on_samples``)."""

import time

import numpy as np
import pytest
import zenoh

from allocator import wire
from allocator.service.node import FRAME_BUDGET, AllocatorNode
from allocator.service.node_config import load_node_config
from allocator.service.zenoh_config import endpoint, free_port, loopback_config
from tests.helpers import ROOT

pytestmark = [pytest.mark.zenoh]


class Sample:
    """What the node reads of a Zenoh sample: its payload's bytes."""

    def __init__(self, payload: bytes):
        self.payload = zenoh.ZBytes(payload)


def frame(seq: int, vehicle: str = "guard-1") -> bytes:
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    return wire.encode(
        "encoder_frame",
        wire.EncoderFrame(vehicle, seq, seq * 1e-3, np.zeros(8), np.zeros(8), flags),
    )  # stamps on the seq


def arrive(node, *payloads: bytes) -> None:
    """``payloads`` as frames that arrived together (one wake-up of the node's loop)."""
    node._on_samples([Sample(payload) for payload in payloads])


@pytest.fixture
def node():
    config = load_node_config(ROOT / "configs" / "paper.toml", "guard-1", "pinv")
    with zenoh.open(loopback_config(listen=[endpoint(free_port())])) as session:
        node = AllocatorNode(session, config)
        node.session = session  # for the tests' own subscribers
        yield node
        node.close()


def test_an_internal_error_on_one_input_is_counted_and_the_next_is_handled(node):
    def broken(_update):
        raise RuntimeError("injected")

    node.handler.trajectory_update = broken
    trajectory = wire.encode(
        "trajectory", wire.TrajectoryUpdate.from_trajectory(node.config.trajectory)
    )
    on_trajectory = node._guard("trajectory", node._on_trajectory)  # as declared
    on_trajectory(Sample(trajectory))
    assert node.health.named_counts()["internal: RuntimeError on trajectory"] == 1
    arrive(node, frame(0))
    assert node.answered == 1  # the frame after it was answered


def test_unsafe_torques_are_replaced_by_zeros(node):
    handle = node.handler.frame
    sent = []

    def nan_torques(value):
        out = handle(value)
        return out._replace(torques=np.full(8, np.nan))

    node.handler.frame = nan_torques
    subscriber = node.session.declare_subscriber(
        node.keys.torques, lambda s: sent.append(s.payload.to_bytes())
    )
    arrive(node, frame(0))
    deadline = time.monotonic() + 10.0
    while not sent and time.monotonic() < deadline:
        time.sleep(0.01)
    subscriber.undeclare()
    assert node.health.named_counts()["internal: unsafe torques, zeros sent"] == 1
    (payload,) = sent
    np.testing.assert_array_equal(wire.decode("torque_command", payload).torques, np.zeros(8))


def test_a_glitched_frame_in_a_batch_does_not_displace_the_frames_in_sequence(node):
    arrive(node, frame(0))
    arrive(node, frame(1), frame(10**6))
    arrive(node, frame(2))
    assert node.answered == 3 and node.handler.last_seq == 2
    assert node.health.rejected() == {"encoders: jump held for confirmation": 1}
    assert node.health.named_counts()["glitch: a held frame not followed, dropped"] == 1


def test_a_batch_answers_its_newest_good_frame(node):
    arrive(node, frame(0), frame(1))
    assert node.answered == 1 and node.handler.last_seq == 1
    assert node.handler.trajectory is node.config.trajectory  # followed, not held
    bad_stamp = wire.encode(
        "encoder_frame", wire.decode("encoder_frame", frame(3))._replace(stamp=0.0)
    )
    arrive(node, frame(2), bad_stamp)
    assert node.answered == 2 and node.handler.last_seq == 2  # not nothing: frame 2
    assert node.health.rejected() == {
        "encoders: superseded by a newer frame": 1,
        "encoders: stamp not increasing": 1,
    }


def test_frames_beyond_the_input_budget_are_counted_and_the_newest_taken(node):
    arrive(node, frame(0), frame(1))
    flood = [frame(1)] * 40 + [frame(seq, "intruder-7") for seq in range(2, 31)]
    arrive(node, *flood[:20], frame(2), *flood[20:])  # a replayed frame, another vehicle's
    assert node.answered == 2 and node.handler.last_seq == 2
    assert node.health.rejected() == {
        "encoders: superseded by a newer frame": 1,  # frame 0
        "encoders: another vehicle": 29,  # told by the first bytes, never decoded
        "encoders: over the input budget": 41 - FRAME_BUDGET,  # replays, the oldest
        "encoders: stale seq": FRAME_BUDGET - 1,  # the replays within the budget
    }


def test_an_oversized_frame_is_rejected_before_it_is_copied(node):
    arrive(node, frame(0) + bytes(2000), frame(0))
    assert node.answered == 1
    assert node.health.rejected() == {"encoders: bad message": 1}
