"""The allocator node's last lines of defence (allocator/service/node.py): an internal error
on one input is logged and counted and the node goes on; a torque command that is not
finite or not within the motor limits is replaced by zeros; a glitched frame queued
with good ones does not displace them. The node runs on a real
loopback session; only the failure is injected (a handler method replaced)."""

import time

import numpy as np
import pytest
import zenoh

from allocator import wire
from allocator.service.node import AllocatorNode
from allocator.service.node_config import load_node_config
from allocator.service.zenoh_config import endpoint, free_port, loopback_config
from tests.helpers import ROOT

pytestmark = [pytest.mark.zenoh]


class Sample:
    """What the node reads of a Zenoh sample: its payload's bytes."""

    def __init__(self, payload: bytes):
        self.payload = zenoh.ZBytes(payload)


def frame(seq: int) -> bytes:
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    return wire.encode(
        "encoder_frame",
        wire.EncoderFrame("guard-1", seq, seq * 1e-3, np.zeros(8), np.zeros(8), flags),
    )  # stamps on the seq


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
    now = time.perf_counter()
    trajectory = wire.encode(
        "trajectory", wire.TrajectoryUpdate.from_trajectory(node.config.trajectory)
    )
    node._handle([("trajectory", Sample(trajectory), now), ("encoders", Sample(frame(0)), now)])
    assert node.health.named_counts()["internal: RuntimeError on trajectory"] == 1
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
    node._handle([("encoders", Sample(frame(0)), time.perf_counter())])
    deadline = time.monotonic() + 10.0
    while not sent and time.monotonic() < deadline:
        time.sleep(0.01)
    subscriber.undeclare()
    assert node.health.named_counts()["internal: unsafe torques, zeros sent"] == 1
    (payload,) = sent
    np.testing.assert_array_equal(wire.decode("torque_command", payload).torques, np.zeros(8))


def test_a_glitched_frame_in_a_batch_does_not_displace_the_frames_in_sequence(node):
    now = time.perf_counter()
    node._handle([("encoders", Sample(frame(0)), now)])
    node._handle([("encoders", Sample(frame(1)), now), ("encoders", Sample(frame(10**6)), now)])
    node._handle([("encoders", Sample(frame(2)), now)])
    assert node.answered == 3 and node.handler.last_seq == 2
    assert node.health.rejected() == {"encoders: jump held for confirmation": 1}
    assert node.health.named_counts()["glitch: a held frame not followed, dropped"] == 1


def test_a_batch_answers_its_newest_good_frame(node):
    now = time.perf_counter()
    node._handle([("encoders", Sample(frame(0)), now), ("encoders", Sample(frame(1)), now)])
    assert node.answered == 1 and node.handler.last_seq == 1
    assert node.handler.trajectory is node.config.trajectory  # followed, not held
    bad_stamp = wire.encode(
        "encoder_frame", wire.decode("encoder_frame", frame(3))._replace(stamp=0.0)
    )
    node._handle([("encoders", Sample(frame(2)), now), ("encoders", Sample(bad_stamp), now)])
    assert node.answered == 2 and node.handler.last_seq == 2  # not nothing: frame 2
    assert node.health.rejected() == {
        "encoders: superseded by a newer frame": 1,
        "encoders: stamp not increasing": 1,
    }
