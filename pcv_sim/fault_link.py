"""A faulty link for fault-injection runs: encoder frames from an in-process DART
plant to an allocator node over Zenoh, dropped, duplicated or delayed on the way.

:class:`FaultyLink` decides, per payload and from its own seeded generator, to
pass it, drop it, send it twice, or hold it back and send it after the next one
(a reorder). :func:`run_faulty_link` plays the plant through such a link, period
by period: it sends frame k, waits for the command answering it when the frame
went through in order (a bounded wait: the allocator must answer every frame it
accepts), applies that command, or none (the drivers hold the last one), and
steps. It then asks the allocator's health queryable for its counters.
"""

from __future__ import annotations

import contextlib
import queue
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from allocator import wire
from allocator.errors import PlantError
from allocator.evaluation.metrics import tracking_error
from allocator.service.waits import ask_health, command_answering
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys
from pcv_sim.experiment import Experiment

if TYPE_CHECKING:
    import zenoh

ANSWER_TIMEOUT = 10.0  # [s] for the command answering a frame that went through


class LinkFaults(NamedTuple):
    """Per-payload fault probabilities, each in [0, 1], their sum <= 1.

    Attributes:
        drop: the payload is lost.
        duplicate: the payload is sent twice in a row.
        delay: the payload is held back and sent after the next one.
        seed: of the link's generator.
    """

    drop: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    seed: int = 0


class FaultyLink:
    """Sends payloads through ``publish`` with the faults of ``faults``.

    Attributes:
        counts: ``{"sent", "dropped", "duplicated", "delayed"}`` so far.
    """

    def __init__(self, publish: Callable[[bytes], None], faults: LinkFaults) -> None:
        for name in ("drop", "duplicate", "delay"):
            if not 0.0 <= getattr(faults, name) <= 1.0:
                raise ValueError(f"{name}: must be in [0, 1]. Got: {getattr(faults, name)}")
        if faults.drop + faults.duplicate + faults.delay > 1.0:
            raise ValueError("drop + duplicate + delay must be <= 1")
        self._publish, self.faults = publish, faults
        self._rng = np.random.default_rng(faults.seed)
        self._held: bytes | None = None
        self.counts = {"sent": 0, "dropped": 0, "duplicated": 0, "delayed": 0}

    def send(self, payload: bytes) -> str:
        """Send ``payload``, then a held one after it; returns its fate: ``"sent"``,
        ``"dropped"``, ``"duplicated"`` or ``"delayed"``. A held payload goes out
        right after the next one that goes out, so it always arrives after a newer
        one; while one is held, a delay draw sends instead."""
        f = self.faults
        u = self._rng.random()
        fate = (
            "dropped"
            if u < f.drop
            else "duplicated"
            if u < f.drop + f.duplicate
            else "delayed"
            if u < f.drop + f.duplicate + f.delay
            else "sent"
        )
        if fate == "delayed" and self._held is not None:
            fate = "sent"
        if fate == "delayed":
            self._held = payload
        elif fate != "dropped":
            self._publish(payload)
            if fate == "duplicated":
                self._publish(payload)
            if self._held is not None:
                self._publish(self._held)  # after a newer one: out of order
                self._held = None
        self.counts[fate] += 1
        return fate

    def flush(self) -> None:
        """Send a payload still held (after the last one: out of order)."""
        if self._held is not None:
            self._publish(self._held)
            self._held = None


class FaultyRun(NamedTuple):
    """What :func:`run_faulty_link` saw.

    Attributes:
        link: the link's counts by fate.
        answered: frames answered with a command (each exactly once).
        unexpected: commands that answered no frame waited for (target 0).
        torques: (steps, 8) motor torque commands applied [N m] (NaN: none).
        error: (steps,) tracking error E(t) from the plant's truth [m].
        health: the allocator's health report after the run.
    """

    link: dict
    answered: int
    unexpected: int
    torques: np.ndarray
    error: np.ndarray
    health: dict


def run_faulty_link(
    experiment: Experiment, session: zenoh.Session, vehicle: str, faults: LinkFaults, steps: int
) -> FaultyRun:
    """Play ``steps`` periods of ``experiment``'s plant to the allocator node of
    ``vehicle`` (already running, reachable from ``session``) through a faulty link.

    Raises:
        PlantError: a frame that went through in order was not answered within
            ``ANSWER_TIMEOUT``.
    """
    import zenoh

    keys = vehicle_keys(vehicle)
    commands: queue.Queue = queue.Queue()
    declarations = contextlib.ExitStack()  # undeclared, then the plant closed, in the finally
    declarations.enter_context(
        session.declare_subscriber(keys.torques, lambda s: commands.put(s.payload.to_bytes()))
    )
    publisher = declarations.enter_context(
        session.declare_publisher(keys.encoders, congestion_control=zenoh.CongestionControl.BLOCK)
    )
    plant = experiment.build_plant()
    link = FaultyLink(publisher.put, faults)
    torques = np.full((steps, 8), np.nan)
    error = np.empty(steps)
    answered = unexpected = 0
    try:
        frame = plant.reset(experiment.seed)
        for k in range(steps):
            fate = link.send(
                wire.encode(
                    MessageKind.ENCODER_FRAME,
                    wire.EncoderFrame(
                        vehicle,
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
            )
            command = None
            if fate in ("sent", "duplicated"):
                command, extra = command_answering(commands, frame.seq, ANSWER_TIMEOUT)
                if command is None:
                    raise PlantError(
                        f"frame {frame.seq} went through but was not answered "
                        f"within {ANSWER_TIMEOUT:g} s"
                    )
                answered += 1
                unexpected += extra
            else:  # nothing to wait for; anything that came is unexpected
                unexpected += _drain(commands)
            if command is not None:
                torques[k] = command.torques
            frame = plant.step(None if command is None else command.torques)
            truth = plant.truth()
            desired = experiment.trajectory.reference(truth.stamp).pose
            error[k] = tracking_error(desired, truth.pose)
        link.flush()
        time.sleep(0.2)  # late strays, if any, are counted
        unexpected += _drain(commands)
        health = ask_health(session, vehicle, timeout=5.0)
        if health is None:
            raise PlantError(f"no answer from {keys.health}")
    finally:
        declarations.close()
        plant.close()
    return FaultyRun(dict(link.counts), answered, unexpected, torques, error, health)


def _drain(commands: queue.Queue) -> int:
    count = 0
    while True:
        try:
            commands.get_nowait()
        except queue.Empty:
            return count
        count += 1
