"""The allocator node's state stream in batches (allocator/service/node.py): one
``AllocatorStates`` per ``[service] state_batch`` answered frames, and the states not
yet sent go out when the frames pause, before a mode switch and when the node stops,
so every answered frame's state arrives, in order. The node runs on a real loopback
session; frames are handed to it as its loop would (``_on_samples``), and the
partial-batch rules are driven directly (no test waits for a timer)."""

import dataclasses
import queue
import threading

import numpy as np
import pytest
import zenoh

from allocator import wire
from allocator.errors import ConfigError
from allocator.service import node as node_module
from allocator.service.node import AllocatorNode
from allocator.service.node_config import DEFAULT_STATE_BATCH, load_node_config
from allocator.service.zenoh_config import endpoint, free_port, loopback_config
from allocator.wire.fast_codec import FAST_ENCODE
from tests.helpers import ROOT

pytestmark = [pytest.mark.zenoh]

TIMEOUT = 10.0  # [s] a bound against hangs, not a timing requirement
VEHICLE = "batch-1"


class Sample:
    """What the node reads of a Zenoh sample: its payload's bytes."""

    def __init__(self, payload: bytes):
        self.payload = zenoh.ZBytes(payload)


def frame(seq: int) -> bytes:
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    return wire.encode(
        "encoder_frame",
        wire.EncoderFrame(VEHICLE, seq, seq * 1e-3, np.zeros(8), np.zeros(8), flags),
    )


class Batches:
    """The node's state messages, decoded, from a subscriber of its session."""

    def __init__(self, node: AllocatorNode, session: zenoh.Session):
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.subscriber = session.declare_subscriber(
            node.keys.state, lambda s: self.inbox.put(s.payload.to_bytes())
        )
        wait_until(lambda: node._state.matching_status.matching)  # the states get built

    def next(self) -> list[int]:
        """The frame seqs of the next message."""
        batch = wire.decode("allocator_states", self.inbox.get(timeout=TIMEOUT))
        assert {s.vehicle for s in batch.states} == {VEHICLE}
        return [s.frame_seq for s in batch.states]

    def none_waiting(self) -> bool:
        return self.inbox.empty()


def wait_until(condition) -> None:
    done = threading.Event()
    for _ in range(int(TIMEOUT / 0.01)):
        if condition():
            return
        done.wait(0.01)
    raise AssertionError("condition not met")


@pytest.fixture
def session():
    with zenoh.open(loopback_config(listen=[endpoint(free_port())])) as session:
        yield session


def make_node(session, state_batch: int) -> AllocatorNode:
    config = load_node_config(ROOT / "configs" / "paper.toml", VEHICLE, "pinv")
    return AllocatorNode(session, dataclasses.replace(config, state_batch=state_batch))


def test_states_go_out_in_batches_and_a_pause_sends_the_rest(session, monkeypatch):
    node = make_node(session, 3)
    try:
        batches = Batches(node, session)
        for seq in range(7):
            node._on_samples([Sample(frame(seq))])
        assert batches.next() == [0, 1, 2]
        assert batches.next() == [3, 4, 5]
        node._flush_paused()  # frame 6's state is newer than STATE_PAUSE: it waits
        assert node._batch and batches.none_waiting()
        monkeypatch.setattr(node_module, "STATE_PAUSE", 0.0)  # as if the frames paused
        node._flush_paused()
        assert batches.next() == [6]
        assert not node._batch
    finally:
        node.close()


def test_the_node_writes_each_state_with_the_compiled_writer(session, monkeypatch):
    """Every answered frame's state is one the compiled writer takes (not protobuf's
    slower one, allocator/wire/fast_codec.py), and the batch is those bytes."""
    kind = wire.MessageKind.ALLOCATOR_STATE
    compiled = FAST_ENCODE[kind]
    written: list[bytes | None] = []

    def counted(value):
        written.append(compiled(value))
        return written[-1]

    monkeypatch.setitem(FAST_ENCODE, kind, counted)
    node = make_node(session, 4)
    try:
        batches = Batches(node, session)
        for seq in range(4):
            node._on_samples([Sample(frame(seq))])
        payload = batches.inbox.get(timeout=TIMEOUT)
        assert len(written) == 4 and None not in written
        assert payload == wire.join_states(written)
        assert [s.frame_seq for s in wire.decode("allocator_states", payload).states] == [
            0,
            1,
            2,
            3,
        ]
    finally:
        node.close()


def test_a_batch_of_one_is_one_message_per_frame(session):
    node = make_node(session, 1)
    try:
        batches = Batches(node, session)
        for seq in range(3):
            node._on_samples([Sample(frame(seq))])
            assert batches.next() == [seq]
    finally:
        node.close()


def test_the_partial_batch_goes_out_when_the_node_closes(session):
    node = make_node(session, 100)
    batches = Batches(node, session)
    for seq in range(5):
        node._on_samples([Sample(frame(seq))])
    assert batches.none_waiting()
    node.close()
    assert batches.next() == [0, 1, 2, 3, 4]


def test_the_loop_sends_the_partial_batch_when_it_stops_and_before_a_mode_switch(
    session, monkeypatch
):
    monkeypatch.setattr(node_module, "STATE_PAUSE", float("inf"))  # no pause flush
    node = make_node(session, 100)
    stop = threading.Event()
    loop = threading.Thread(target=node.run, args=(stop,), daemon=True)
    try:
        batches = Batches(node, session)
        frames = session.declare_publisher(node.keys.encoders)
        loop.start()
        wait_until(lambda: frames.matching_status.matching)
        frames.put(frame(0))
        wait_until(lambda: node.answered == 1)
        frames.put(frame(1))
        wait_until(lambda: node.answered == 2)
        request = wire.encode("mode_request", wire.ModeRequest(mode="qp"))
        (reply,) = session.get(node.keys.mode, payload=request, timeout=TIMEOUT)
        assert wire.decode("mode_reply", reply.ok.payload.to_bytes()).accepted
        assert batches.next() == [0, 1]  # before the switch: the old mode's states
        frames.put(frame(2))
        wait_until(lambda: node.answered == 3)
        assert batches.none_waiting()
        stop.set()
        loop.join(TIMEOUT)
        assert not loop.is_alive()
        assert batches.next() == [2]  # on stop
    finally:
        stop.set()
        node.close()


def test_state_batch_is_read_from_the_service_table(tmp_path):
    paper = ROOT / "configs" / "paper.toml"
    text = paper.read_text().replace('"vehicles/', f'"{paper.parent}/vehicles/')
    assert load_node_config(paper, VEHICLE, "pinv").state_batch == DEFAULT_STATE_BATCH == 10
    path = tmp_path / "exp.toml"
    for value in (1, 1000):
        path.write_text(text + f"\n[service]\nstate_batch = {value}\n")
        assert load_node_config(path, VEHICLE, "pinv").state_batch == value
    for bad in ("0", "1001", "2.5", "true"):
        path.write_text(text + f"\n[service]\nstate_batch = {bad}\n")
        with pytest.raises(ConfigError, match="service.state_batch: must be") as caught:
            load_node_config(path, VEHICLE, "pinv")
        assert "\n" not in str(caught.value)
