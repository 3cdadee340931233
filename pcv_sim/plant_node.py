"""The plant node: the DART plant of an experiment served over Zenoh.

::

    pcv plant CONFIG [--vehicle ID] [--clock lockstep|realtime] [--duration S]
                     [--listen tcp/127.0.0.1:PORT] [--connect tcp/127.0.0.1:PORT]
                     [--cpu N] [--realtime] [--spin S]

Under ``pcv/<vehicle>/`` (:mod:`allocator.wire.keys`) the node publishes ``encoders``
(:class:`~allocator.wire.codec.EncoderFrame`) and ``truth``
(:class:`~allocator.wire.codec.GroundTruth`), subscribes to ``torques`` and declares
the liveliness token ``alive/plant``.

Clock ``lockstep``: the node waits for the allocator (its token and a subscriber
on ``encoders``), publishes frame 0, then for each period waits for the command
answering the last frame (``frame_seq`` equal to its seq), applies it for one
control period through the motor drivers, and publishes the next frame and its
truth. Commands that do not decode, name another vehicle or answer another frame
are rejected (logged with the reason, counted) and never applied. The run is
deterministic: the same as :func:`pcv_sim.experiment.run_mode` in one process.

Clock ``realtime``: one frame per ``control_period`` of wall-clock time, published at
the period boundary; the newest command applied, stepped as soon as the one answering
the frame just published arrives (the next frame then waits, encoded, for its
boundary), the last one held by the drivers when none arrived (their watchdog acts on
silence); :meth:`PlantNode.run_realtime` counts on-time commands and missed deadlines.

Commands wait in a bounded inbox (:data:`COMMAND_INBOX`, a Zenoh FIFO channel), which
the node's loop reads itself: a wait polls it for the node's spin (:data:`COMMAND_SPIN`,
``pcv plant --spin S``), then sleeps in slices of :data:`COMMAND_SLICE` between two polls,
so a command that comes within the spin finds the loop running on a warm core instead of
waking it (as the allocator node waits for its frames: ``pcv serve --spin``). While
another process contends for the node's CPU the spin backs off and the waits sleep at
once (:class:`allocator.service.spin.Spin`).

``pcv plant --cpu N`` pins the node to CPU N and ``--realtime`` asks for SCHED_FIFO
(:mod:`allocator.service.process_tuning`; docs/performance.md, "Realtime over Zenoh").
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from allocator import wire
from allocator.errors import MessageError, NodeNotAnswering, PlantError
from allocator.evaluation.metrics import contact_slip_speed
from allocator.evaluation.run_record import RunRecord, record_of_states
from allocator.service.health import CounterKind, Health
from allocator.service.node_config import DEFAULT_VEHICLE
from allocator.service.process_tuning import freeze_gc, tune_process
from allocator.service.spin import Spin
from allocator.service.waits import wait_for_node
from allocator.service.zenoh_config import open_session
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys
from pcv_sim.experiment import Experiment
from pcv_sim.plant import EncoderFrame, PlantTruth

if TYPE_CHECKING:
    import zenoh

#: ``on_step(k, command, truth)`` of :meth:`PlantNode.run_lockstep`: the command applied
#: in period k and the truth after it
LockstepStep = Callable[[int, wire.TorqueCommand, PlantTruth], None]
#: the same for :meth:`PlantNode.run_realtime`: the command is None if none arrived in time
RealtimeStep = Callable[[int, wire.TorqueCommand | None, PlantTruth], None]

log = logging.getLogger("pcv.plant")

START_TIMEOUT = 30.0  # [s] wait for the allocator to appear
COMMAND_TIMEOUT = 10.0  # [s] wait for one command in lockstep
POLL_INTERVAL = 0.1  # [s]
#: [s] the last part of a wait for a period boundary spent spinning on the clock (a sleep
#: overshoots by ~60-100 us)
SPIN = 150e-6
#: commands the inbox holds (a Zenoh FIFO channel; when it is full, Zenoh waits before
#: delivering more); also the most commands a realtime period reads past its boundary
COMMAND_INBOX = 256
#: [s] a wait for a command polls the inbox this long before it sleeps between polls
#: (``pcv plant --spin``; 0: sleep at once): the answer to a frame, ~0.3-0.5 ms after it,
#: then finds the loop running (docs/performance.md, "The plant's command wait and the
#: yield").
#: Bounded: a longer wait sleeps in :data:`COMMAND_SLICE` slices.
COMMAND_SPIN = 0.002
#: [s] after the spin, a wait sleeps this long between two polls of the inbox (the
#: channel has no timed receive; a sleep of 100 us returns after ~150 us)
COMMAND_SLICE = 100e-6
#: allocator state messages (``AllocatorStates``, a batch each) the inbox of ``record_state``
#: holds; the loops drain it once a period,
#: after publishing a frame (off the critical path), so it holds the states of a few periods
STATE_INBOX = 4096


class PlantNode:
    """The plant node on an open Zenoh session.

    Attributes:
        health: counters (:mod:`allocator.service.health`): rejected commands by reason
            (``"torques: <reason>"``), watchdog trips, missed deadlines.
        frames: frames published.
        frame_sent: ``time.perf_counter()`` [s] just after the last frame went out.
    """

    def __init__(
        self,
        session: zenoh.Session,
        experiment: Experiment,
        vehicle_id: str = DEFAULT_VEHICLE,
        record_state: bool = False,
        spin: float | None = None,
    ) -> None:
        import zenoh

        self.session, self.experiment, self.vehicle_id = session, experiment, vehicle_id
        self.spin = Spin(COMMAND_SPIN if spin is None else spin)  # None: :data:`COMMAND_SPIN`
        self.keys = vehicle_keys(vehicle_id)
        self.plant = experiment.build_plant()
        self.period = self.plant.config.control_period
        self.health = Health("plant", vehicle_id, log)
        self.frames = 0
        self.frame_sent = 0.0
        self._tripped = False
        self._states: Any = None  # the states' inbox (``record_state``), drained by the loop
        self._states_taken: collections.deque = collections.deque()  # drained, for :meth:`states`
        block = zenoh.CongestionControl.BLOCK
        self._declarations = contextlib.ExitStack()  # undeclared in reverse order by close()
        declare = self._declarations.enter_context
        self._command_subscriber = declare(
            session.declare_subscriber(self.keys.torques, zenoh.handlers.FifoChannel(COMMAND_INBOX))
        )
        self._commands = self._command_subscriber.handler  # the inbox, read by the loop
        if record_state:  # a channel, not a callback: no Python thread taking the GIL per state
            self._states = declare(
                session.declare_subscriber(self.keys.state, zenoh.handlers.FifoChannel(STATE_INBOX))
            ).handler
        self._encoders = declare(
            session.declare_publisher(self.keys.encoders, congestion_control=block, express=True)
        )
        self._truth = declare(session.declare_publisher(self.keys.truth, congestion_control=block))
        declare(session.liveliness().declare_token(self.keys.alive_plant))

    def _reject(self, reason: str, detail: object) -> None:
        self.health.count(CounterKind.TORQUES, reason, detail)

    def wait_for_allocator(self, stop: threading.Event, timeout: float = START_TIMEOUT) -> None:
        """Block until the allocator's token is alive, it subscribes to the frames and
        it answers a health query (or ``stop`` is set):
        :func:`allocator.service.waits.wait_for_node`. The query travels after this
        node's subscriber declarations, so once answered the allocator knows where to
        send the commands.

        Raises:
            NodeNotAnswering: not within ``timeout``.
        """
        try:
            wait_for_node(self.session, self.vehicle_id, timeout, self._encoders, stop, token=True)
        except NodeNotAnswering:
            raise NodeNotAnswering(
                f"no allocator on {self.keys.alive_allocator} within {timeout:g} s"
            ) from None

    def _frame_payload(self, frame: EncoderFrame) -> bytes:
        """``frame`` encoded for the wire."""
        return wire.encode(
            MessageKind.ENCODER_FRAME,
            wire.EncoderFrame(
                self.vehicle_id,
                frame.seq,
                frame.stamp,
                frame.positions,
                frame.rates,
                wire.DriverFlags(
                    frame.flags.saturated,
                    frame.flags.back_emf_limited,
                    frame.flags.watchdog_tripped,
                ),
            ),
        )

    def _publish(self, frame: EncoderFrame, payload: bytes | None = None) -> PlantTruth:
        """Publish ``frame`` (``payload``: its encoding, if already made), then compute
        and publish its truth (after: the frame is what the allocator waits for;
        encoded only when someone subscribes to it); returns the truth."""
        self._encoders.put(self._frame_payload(frame) if payload is None else payload)
        self.frame_sent = time.perf_counter()
        self.spin.yield_cpu()  # the frame goes out before the truth is computed
        truth = self.plant.truth()
        # zenoh's stub types matching_status as bool; it is a MatchingStatus (.matching)
        if self._truth.matching_status.matching:  # type: ignore[attr-defined]
            self._truth.put(  # (nobody subscribes: nothing to encode, it would go nowhere)
                wire.encode(
                    MessageKind.GROUND_TRUTH,
                    wire.GroundTruth(
                        self.vehicle_id,
                        frame.seq,
                        frame.stamp,
                        truth.pose,
                        truth.twist,
                        truth.contact_slip,
                        truth.mu,
                    ),
                )
            )
        self.frames += 1
        tripped = bool(frame.flags.watchdog_tripped.any())
        if tripped and not self._tripped:
            self.health.count(CounterKind.WATCHDOG, "tripped", f"frame {frame.seq}")
        self._tripped = tripped
        return truth

    def _command_for(
        self, seq: int, stop: threading.Event, timeout: float
    ) -> wire.TorqueCommand | None:
        """The command answering frame ``seq`` (others are rejected); None if stopped.
        The inbox is polled for :attr:`spin`, then in slices (:func:`next_sample`)."""
        now = time.monotonic()
        deadline, spin_end = now + timeout, now + self.spin.budget
        while not stop.is_set():
            now = time.monotonic()
            if now >= deadline:
                break
            until = min(deadline, now + POLL_INTERVAL)
            sample = next_sample(self._commands, until, self.spin, spin_end)
            if sample is None:
                continue
            command = self._accept(sample)
            if command is None:
                continue
            if command.frame_seq != seq:
                self._reject("answers another frame", f"frame_seq {command.frame_seq}, want {seq}")
            else:
                return command
        if stop.is_set():
            return None
        raise NodeNotAnswering(f"no command answering frame {seq} within {timeout:g} s")

    def run_lockstep(
        self, steps: int, stop: threading.Event, on_step: LockstepStep | None = None
    ) -> None:
        """Reset, then ``steps`` lockstep periods (fewer if ``stop`` is set);
        ``on_step(k, command, truth)`` after each.

        Raises:
            NodeNotAnswering: the allocator is missing or silent for ``COMMAND_TIMEOUT``.
        """
        self.wait_for_allocator(stop)
        if stop.is_set():
            return
        frame = self.plant.reset(self.experiment.seed)
        self._publish(frame)
        log.info("plant %s: lockstep, %d period(s) of %g s", self.vehicle_id, steps, self.period)
        start = time.perf_counter()
        for k in range(steps):
            self._drain_states()
            command = self._command_for(frame.seq, stop, COMMAND_TIMEOUT)
            if command is None:
                log.info("plant %s: stopped after %d period(s)", self.vehicle_id, k)
                steps = k
                break
            frame = self.plant.step(command.torques)
            truth = self._publish(frame)
            if on_step is not None:
                on_step(k, command, truth)
        wall = time.perf_counter() - start
        log.info(
            "plant %s: %d lockstep period(s) in %.2f s (%.0f steps/s)",
            self.vehicle_id,
            steps,
            wall,
            steps / wall if wall > 0 else 0.0,
        )

    def run_realtime(
        self, steps: int, stop: threading.Event, on_step: RealtimeStep | None = None
    ) -> dict[str, Any]:
        """Reset, then ``steps`` periods at wall-clock rate (fewer if ``stop`` is set).

        Frame k goes out at the period boundary k (frame 0 at the start). Until the next
        boundary the node takes the newest command answering a frame not older than the
        last applied one; as soon as the command answering frame k itself arrives (none
        can be newer), it applies it and steps the plant, encodes frame k + 1 and holds
        it until the boundary (a sleep, then a spin of :data:`SPIN` or the :attr:`spin`'s
        allowance, whichever is longer: at 1 kHz the whole wait is spun by default, while
        the CPU is not contended). With no such
        command by the boundary, it steps on what it has (the drivers hold the last
        command and their watchdog acts on silence) and publishes at once. The plant's
        step and the frame's encoding are thus off the allocator's budget when it answers
        in time: the whole period is its. ``on_step(k, command, truth)`` after each
        period (``command`` None when none was applied).

        Returns:
            ``{"periods", "on_time", "late", "held", "missed_deadlines"}``: periods
            run; periods whose applied command answered the frame just published
            (it arrived before the next boundary); periods that applied a command
            answering an older frame; periods without a new command; periods that
            ended late by more than one period (the schedule is then re-based).
        """
        self.wait_for_allocator(stop)
        counts = {"periods": 0, "on_time": 0, "late": 0, "held": 0, "missed_deadlines": 0}
        if stop.is_set():
            return counts
        frame = self.plant.reset(self.experiment.seed)
        self._publish(frame)
        applied = -1
        deadline = time.monotonic() + self.period
        for k in range(steps):
            if stop.is_set():
                break
            self._drain_states()
            command = self._newest_command(frame.seq, applied, deadline)
            if command is None:
                counts["held"] += 1
            else:
                applied = command.frame_seq
                counts["on_time" if applied == frame.seq else "late"] += 1
            frame = self.plant.step(None if command is None else command.torques)
            payload = self._frame_payload(frame)
            _wait_until(deadline, self.spin.allowance())
            truth = self._publish(frame, payload)
            counts["periods"] += 1
            if on_step is not None:
                on_step(k, command, truth)
            deadline += self.period
            if time.monotonic() - deadline > self.period:
                counts["missed_deadlines"] += 1
                self.health.count(CounterKind.DEADLINE, "missed", f"period {k}", logging.INFO)
                deadline = time.monotonic() + self.period
        log.info("plant %s: realtime %s", self.vehicle_id, json.dumps(dict(counts)))
        return counts

    def _newest_command(self, seq: int, applied: int, deadline: float) -> wire.TorqueCommand | None:
        """The newest command answering a frame in ``applied + 1 .. seq`` received by
        ``deadline`` (monotonic [s]), returned as soon as the one answering ``seq``
        arrives; the others are rejected. Past the deadline, the commands already
        waiting are still read (no more, and at most :data:`COMMAND_INBOX`). None if
        there is none. The inbox is polled for :attr:`spin`, then in slices
        (:func:`next_sample`)."""
        command = None
        spin_end = time.monotonic() + self.spin.budget
        late_reads = COMMAND_INBOX
        while late_reads > 0:  # past the deadline: what is waiting, one poll each
            sample = next_sample(self._commands, deadline, self.spin, spin_end)
            if sample is None:
                break
            if time.monotonic() >= deadline:
                late_reads -= 1
            candidate = self._accept(sample)
            if candidate is None:
                continue
            newest = applied if command is None else command.frame_seq
            if newest < candidate.frame_seq <= seq:
                command = candidate
                if candidate.frame_seq == seq:
                    break  # none can be newer
            else:
                self._reject(
                    "stale or future frame_seq",
                    f"frame_seq {candidate.frame_seq}, newest {newest}, current {seq}",
                )
        return command

    def _drain_states(self) -> None:
        """Move the states waiting in their inbox (``record_state``) to the list
        :meth:`states` reads (a few microseconds; nothing without ``record_state``)."""
        if self._states is not None:
            while (sample := self._states.try_recv()) is not None:
                self._states_taken.append(sample)

    def _accept(self, sample: zenoh.Sample) -> wire.TorqueCommand | None:
        """The decoded command if it is for this vehicle; else rejected (None)."""
        try:
            command = wire.decode(MessageKind.TORQUE_COMMAND, sample.payload.to_bytes())
        except MessageError as exc:
            self._reject("bad message", exc)
            return None
        if command.vehicle != self.vehicle_id:
            self._reject("another vehicle", command.vehicle)
            return None
        return command

    def states(self, count: int, stop: threading.Event, timeout: float = COMMAND_TIMEOUT) -> dict:
        """The allocator states received (``record_state``), by frame seq, waiting until
        frames ``0 .. count - 1`` are in, or until ``timeout`` [s] passes without a new
        state (the deadline restarts on progress: a long run's backlog is collected
        whatever its length). O(1) per state (issue 14: it was O(N) per state, so a 100 s
        run's backlog outlived a fixed deadline)."""
        states: dict[int, wire.AllocatorState] = {}
        wanted = 0  # distinct seqs in 0 .. count - 1 received
        deadline = time.monotonic() + timeout
        taken = self._states_taken
        while not stop.is_set() and wanted < count and time.monotonic() < deadline:
            sample = taken.popleft() if taken else None
            if sample is None:
                if self._states is None:  # no ``record_state``: nothing more will come
                    break
                now = time.monotonic()
                sample = next_sample(self._states, min(deadline, now + POLL_INTERVAL))
                if sample is None:
                    continue
            try:
                batch = wire.decode(MessageKind.ALLOCATOR_STATES, sample.payload.to_bytes())
            except MessageError as exc:
                self.health.count(CounterKind.STATE, "bad message", exc)
                continue
            vehicle = batch.states[0].vehicle  # one vehicle per batch (the reader's rule)
            if vehicle != self.vehicle_id:
                self.health.count(CounterKind.STATE, "another vehicle", vehicle)
                continue
            for state in batch.states:
                if 0 <= state.frame_seq < count and state.frame_seq not in states:
                    wanted += 1
                    deadline = time.monotonic() + timeout
                states[state.frame_seq] = state
        return states

    def close(self) -> None:
        """Undeclare everything and close the plant (idempotent)."""
        self._declarations.close()
        self.plant.close()
        log.info(
            "plant %s stopped: %d frame(s) published; counts: %s",
            self.vehicle_id,
            self.frames,
            self.health.summary(),
        )


def run_plant(
    experiment: Experiment,
    zenoh_config: zenoh.Config,
    steps: int | None = None,
    vehicle_id: str = DEFAULT_VEHICLE,
    stop: threading.Event | None = None,
    clock: str = "lockstep",
    *,
    cpu: int | None = None,
    realtime: bool = False,
    spin: float | None = None,
) -> int:
    """``pcv plant``: open a session, run ``steps`` periods (default: the experiment's
    duration) on ``clock`` (``lockstep`` or ``realtime``), close. ``cpu``, ``realtime``:
    ``--cpu N --realtime`` (:func:`~allocator.service.process_tuning.tune_process`,
    before the session opens); the start-up heap is frozen out of the garbage
    collector's reach before the loop. ``spin``: ``--spin S``, the command wait's poll
    [s] (default :data:`COMMAND_SPIN`). Returns the number of frames published."""
    stop = stop or threading.Event()
    steps = steps if steps is not None else _steps(experiment)
    tune_process(cpu, realtime)
    with open_session(zenoh_config) as session:
        node = PlantNode(session, experiment, vehicle_id, spin=spin)
        freeze_gc()
        try:
            (node.run_realtime if clock == "realtime" else node.run_lockstep)(steps, stop)
        finally:
            node.close()
    return node.frames


def next_sample(
    inbox: Any, until: float, spin: Spin | None = None, spin_end: float = math.inf
) -> Any:
    """The next sample of ``inbox`` (a Zenoh FIFO channel's handler), waiting for it until
    ``until`` (monotonic [s]): polled by ``spin`` (:meth:`Spin.poll
    <allocator.service.spin.Spin.poll>`: for its allowance, not past ``spin_end``,
    yielding the CPU between two polls), then with sleeps of :data:`COMMAND_SLICE`
    between two polls (the channel's ``recv()`` has no timeout). None if none came by
    ``until``; one poll if that is already past."""
    if (sample := inbox.try_recv()) is not None:
        return sample
    if spin is not None:
        sample = spin.poll(inbox.try_recv, min(spin_end, until))
        if sample is not None:
            return sample
    clock = time.monotonic
    now = clock()
    while now < until:
        time.sleep(min(COMMAND_SLICE, until - now))
        if (sample := inbox.try_recv()) is not None:
            return sample
        now = clock()
    return None


def _wait_until(deadline: float, spin: float = 0.0) -> None:
    """Return at ``deadline`` (monotonic [s]): sleep to ``max(SPIN, spin)`` [s] before it
    (:data:`SPIN`), then spin, yielding the CPU between two looks at the clock (a wait
    shorter than the node's spin is spun whole: the period's next frame goes out, and the
    next step runs, on a warm core instead of after a cold wake-up)."""
    left = deadline - time.monotonic() - max(SPIN, spin)
    if left > 0:
        time.sleep(left)
    while time.monotonic() < deadline:
        os.sched_yield()


def _steps(experiment: Experiment) -> int:
    return round(experiment.duration / experiment.plant_config.control_period)


def record_lockstep(
    experiment: Experiment,
    mode: str,
    zenoh_config: zenoh.Config,
    vehicle_id: str = DEFAULT_VEHICLE,
) -> RunRecord:
    """One lockstep run over Zenoh against an allocator node running ``mode``, logged
    like :func:`pcv_sim.experiment.run_mode` (row k: the command answering frame k, the
    truth after it, the allocator's state of frame k)."""
    start_wall = time.perf_counter()
    stop = threading.Event()
    steps = _steps(experiment)
    rows = {
        key: np.empty((steps, *shape))
        for key, shape in (
            ("desired", (3,)),
            ("actual", (3,)),
            ("contact_slip", (4,)),
            ("torques", (8,)),
        )
    }

    def on_step(k: int, command: wire.TorqueCommand, truth: PlantTruth) -> None:
        rows["desired"][k] = experiment.trajectory.reference((k + 1) * node.period).pose
        rows["actual"][k] = truth.pose
        rows["contact_slip"][k] = contact_slip_speed(truth.contact_slip)
        rows["torques"][k] = command.torques

    with open_session(zenoh_config) as session:
        node = PlantNode(session, experiment, vehicle_id, record_state=True)
        try:
            node.run_lockstep(steps, stop, on_step)
            states = node.states(steps, stop)
        finally:
            node.close()
    missing = [k for k in range(steps) if k not in states]
    if missing:
        raise PlantError(f"{len(missing)} allocator state(s) missing, first for frame {missing[0]}")
    return record_of_states(
        mode,
        np.arange(1, steps + 1, dtype=np.float64) * node.period,
        [states[k] for k in range(steps)],
        rows["torques"],
        desired=rows["desired"],
        actual=rows["actual"],
        contact_slip=rows["contact_slip"],
        wall=time.perf_counter() - start_wall,
    )
