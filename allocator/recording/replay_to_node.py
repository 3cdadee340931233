"""Replay a recording onto Zenoh: the recorded encoder frames and trajectory messages
sent, in file order, to a running allocator node (``pcv serve``), which answers
them as it would a plant (``pcv replay FILE --to-node``).

The client acts as the plant: it declares the ``alive/plant`` token (a node whose
earlier plant went away starts over on the first frame), sends each frame under the
node's vehicle id and waits for the command answering it before the next (lockstep;
a frame the node rejects is counted as unanswered after ``answer_timeout``), then
collects the node's states. The result is a :class:`~allocator.recording.replay.ReplayResult`
like the offline replay's, so the same table compares the node's commands with the
recorded ones.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import time
from collections import Counter
from typing import TYPE_CHECKING

import numpy as np

from allocator import wire
from allocator.errors import MessageError, ReplayClientError
from allocator.evaluation.run_record import record_of_states
from allocator.recording.reader import Recording, read_recording
from allocator.recording.replay import ReplayResult, recorded_rows, replay_inputs
from allocator.recording.writer import RecordingError
from allocator.service.waits import command_answering, wait_for_node
from allocator.service.zenoh_config import open_session
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("pcv.replay")

START_TIMEOUT = 30.0  # [s] for the node to answer a health query
ANSWER_TIMEOUT = 2.0  # [s] per frame
GIVE_UP_AFTER = 3  # consecutive unanswered frames: the node is not answering


def replay_to_node(
    recording: Recording | str,
    zenoh_config: zenoh.Config,
    vehicle: str | None = None,
    answer_timeout: float = ANSWER_TIMEOUT,
) -> ReplayResult:
    """Send the recording's frames and trajectories to the node of ``vehicle``
    (default: the recorded vehicle) and collect its answers.

    Raises:
        NodeNotAnswering: no node answers within ``START_TIMEOUT``.
        ReplayClientError: ``GIVE_UP_AFTER`` frames in a row go unanswered.
        RecordingError: the recording has no frame.
    """
    import zenoh

    if not isinstance(recording, Recording):
        recording = read_recording(recording)
    vehicle = vehicle or recording.vehicle
    keys = vehicle_keys(vehicle)
    commands: queue.Queue = queue.Queue()
    states: queue.Queue = queue.Queue()
    block = zenoh.CongestionControl.BLOCK
    answers: dict[int, wire.TorqueCommand] = {}
    unanswered = in_a_row = not_sent = 0
    last_seq, last_stamp = -1, -1.0  # of the last answered frame
    with open_session(zenoh_config) as session, contextlib.ExitStack() as declarations:
        declare = declarations.enter_context  # undeclared in reverse order, before the close
        declare(
            session.declare_subscriber(keys.torques, lambda s: commands.put(s.payload.to_bytes()))
        )
        declare(session.declare_subscriber(keys.state, lambda s: states.put(s.payload.to_bytes())))
        encoders = declare(session.declare_publisher(keys.encoders, congestion_control=block))
        trajectory = declare(session.declare_publisher(keys.trajectory, congestion_control=block))
        declare(session.liveliness().declare_token(keys.alive_plant))
        wait_for_node(session, vehicle, START_TIMEOUT, encoders)
        start = time.perf_counter()
        for suffix, value in replay_inputs(recording):
            if suffix == "trajectory":
                trajectory.put(wire.encode(MessageKind.TRAJECTORY, value))
                continue
            if value.seq <= last_seq or value.stamp <= last_stamp:
                not_sent += 1  # the node would reject it: no need to wait for it
                continue
            encoders.put(wire.encode(MessageKind.ENCODER_FRAME, value._replace(vehicle=vehicle)))
            command, _ = command_answering(commands, value.seq, answer_timeout)
            if command is None:
                unanswered += 1
                in_a_row += 1
                if in_a_row >= GIVE_UP_AFTER:
                    raise ReplayClientError(
                        f"{keys.encoders}: {in_a_row} frames in a row unanswered (up to seq "
                        f"{value.seq}); is another plant running, or the node's vehicle "
                        "another?"
                    )
                continue
            in_a_row = 0
            answers[value.seq] = command
            last_seq, last_stamp = value.seq, value.stamp
        wall = time.perf_counter() - start
        by_seq = _states(states, set(answers))
    if not answers:
        raise RecordingError(f"{recording.path}: no encoder frame was answered")
    seqs = np.array(sorted(answers), dtype=np.int64)
    ordered = [by_seq.get(int(seq)) for seq in seqs]
    first = next((s for s in ordered if s is not None), None)
    recorded, recorded_slip = recorded_rows(recording, seqs)
    run = record_of_states(
        answers[int(seqs[0])].mode,
        np.array([answers[seq].frame_stamp for seq in seqs.tolist()]),
        ordered,
        np.array([answers[seq].torques for seq in seqs.tolist()]),
        statuses=dict(Counter(answers[seq].status for seq in seqs.tolist())),
        wall=wall,
    )
    return ReplayResult(
        run,
        first.solver if first is not None else "?",
        seqs,
        recorded,
        recorded_slip,
        np.array([-1 if s is None else s.iterations for s in ordered]),
        {
            key: n
            for key, n in (
                ("encoders: unanswered by the node", unanswered),
                ("encoders: not sent, not above the last answered", not_sent),
            )
            if n
        },
        ordered,
    )


def _states(states: queue.Queue, seqs: set, timeout: float = 2.0) -> dict:
    """The node's states by frame seq (its ``AllocatorStates`` unpacked), waiting up to
    ``timeout`` for those of ``seqs``."""
    found: dict[int, wire.AllocatorState] = {}
    deadline = time.monotonic() + timeout
    while not seqs <= found.keys() and (left := deadline - time.monotonic()) > 0:
        try:
            batch = wire.decode(MessageKind.ALLOCATOR_STATES, states.get(timeout=left))
        except queue.Empty:
            break
        except MessageError:
            continue
        for state in batch.states:
            found[state.frame_seq] = state
    return found
