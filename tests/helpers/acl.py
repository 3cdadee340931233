"""Sessions of a secured vehicle network and the attacks tried on it, for
tests/service/test_access_control.py and bench/access_control.py (docs/security.md).

The hub is an allocator node on ``configs/zenoh/secure/allocator.json5``; every
other session is a :class:`Party` connecting to it with
``configs/zenoh/secure/client.json5`` and the TEST ONLY credentials of
``configs/zenoh/test-credentials/``. What took effect is read on the receiving
side: the torque commands the plant's session received, and the desired pose and
mode of the allocator's states (the allocator's own output).
"""

from __future__ import annotations

import math
import queue
import time

import numpy as np
import zenoh

from allocator import wire
from allocator.control.trajectory import Line, Trajectory
from allocator.service.waits import wait_for_node
from allocator.service.zenoh_config import Credentials, loopback_config, read_credentials
from allocator.wire.keys import vehicle_keys
from tests.helpers import ROOT

HUB = ROOT / "configs" / "zenoh" / "secure" / "allocator.json5"
CLIENT = ROOT / "configs" / "zenoh" / "secure" / "client.json5"
TEST_CREDENTIALS = ROOT / "configs" / "zenoh" / "test-credentials"
TIMEOUT = 10.0  # [s] bound on any one expected message

FORGED_SEQ = 900_000  # frame_seq of forged torque commands: no plant frame has it
GOOD_START = (1.0, 0.0, 0.0)  # the operator's trajectory starts (and is held) here
FORGED_START = (0.0, 1.5, 0.0)  # a forged trajectory's start pose (within max_start_distance)


def credentials(user: str) -> Credentials:
    """The TEST ONLY credentials of ``user`` (plant, operator, viewer, guest, allocator)."""
    return read_credentials(TEST_CREDENTIALS / f"{user}.toml")


def frame(vehicle: str, seq: int, stamp: float | None = None) -> bytes:
    """An encoder frame of a vehicle at rest (zero positions and rates), stamped
    ``seq`` ms unless ``stamp`` [s] is given."""
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    stamp = seq * 1e-3 if stamp is None else stamp
    return wire.encode(
        "encoder_frame",
        wire.EncoderFrame(vehicle, seq, stamp, np.zeros(8), np.zeros(8), flags),
    )


def trajectory(start: tuple) -> bytes:
    """A replace: a slow line from ``start``, t = 0 at the next frame."""
    line = Trajectory([Line(duration=5.0, speed=0.01, direction=0.0, ramp=1.0)], start)
    return wire.encode("trajectory", wire.TrajectoryUpdate.from_trajectory(line))


def forged_torques(vehicle: str, index: int) -> bytes:
    """A well-formed torque command that answers no frame (``FORGED_SEQ + index``)."""
    return wire.encode(
        "torque_command",
        wire.TorqueCommand(vehicle, FORGED_SEQ + index, 0.0, np.full(8, 5.0), "pinv", "optimal"),
    )


class Party:
    """One session at the hub, as ``user`` (or unauthenticated) in ``mode``.

    Collects the torque commands and allocator states of ``vehicle`` it is let to
    receive. ``zenoh.open`` raises ``zenoh.ZError`` in client mode when the hub
    refuses the link (no or wrong credentials); in peer mode it opens anyway, with
    no link (:attr:`linked` False).
    """

    def __init__(
        self, where: str, vehicle: str, creds: Credentials | None = None, mode: str = "client"
    ):
        self.vehicle, self.keys = vehicle, vehicle_keys(vehicle)
        self.session = zenoh.open(
            loopback_config(
                connect=[where], config_file=CLIENT, credentials=creds, overrides={"mode": mode}
            )
        )
        self.torques: queue.SimpleQueue = queue.SimpleQueue()
        self.states: queue.SimpleQueue = queue.SimpleQueue()
        self._declared = [
            self.session.declare_subscriber(
                self.keys.torques,
                lambda s: self.torques.put(wire.decode("torque_command", s.payload.to_bytes())),
            ),
            self.session.declare_subscriber(self.keys.state, self._on_states),
        ]
        self._publishers: dict[str, object] = {}

    def _on_states(self, sample) -> None:  # an AllocatorStates: the states of a few periods
        for state in wire.decode("allocator_states", sample.payload.to_bytes()).states:
            self.states.put(state)

    @property
    def linked(self) -> bool:
        """The session has a link to a router or peer."""
        info = self.session.info
        return bool(list(info.routers_zid()) or list(info.peers_zid()))

    def publisher(self, key: str):
        if key not in self._publishers:
            self._publishers[key] = self.session.declare_publisher(key)
        return self._publishers[key]

    def put(self, key: str, payload: bytes) -> None:
        self.publisher(key).put(payload)

    def mode(self, request: wire.ModeRequest, timeout: float = TIMEOUT) -> list:
        """The :class:`~allocator.wire.codec.ModeReply` answers (none if not let through)."""
        replies = self.session.get(
            self.keys.mode, timeout=timeout, payload=wire.encode("mode_request", request)
        )
        return [
            wire.decode("mode_reply", r.ok.payload.to_bytes()) for r in replies if r.ok is not None
        ]

    def wait_for_allocator(self, timeout: float = 30.0) -> None:
        """Until the allocator's token is seen, it answers a health query and
        subscribes to the frames (a bound against hangs, not a timing requirement)."""
        wait_for_node(
            self.session, self.vehicle, timeout, self.publisher(self.keys.encoders), token=True
        )

    def close(self) -> None:
        for item in [*self._publishers.values(), *self._declared]:
            item.undeclare()
        self.session.close()


class Plant(Party):
    """The plant's session: sends frames, counts the commands and states it gets."""

    def __init__(self, where: str, vehicle: str):
        super().__init__(where, vehicle, credentials("plant"))
        self.vehicle, self.seq = vehicle, -1
        self.answers = 0  # commands answering this session's frames
        self.forged = 0  # commands answering no frame: forged (FORGED_SEQ + i)

    def step(self) -> wire.AllocatorState:
        """Send the next frame; return the allocator's state for it (after its command)."""
        self.seq += 1
        self.put(self.keys.encoders, frame(self.vehicle, self.seq))
        deadline = time.monotonic() + TIMEOUT
        while True:
            command = self.torques.get(timeout=max(0.0, deadline - time.monotonic()))
            if command.frame_seq >= FORGED_SEQ:
                self.forged += 1
            elif command.frame_seq == self.seq:
                self.answers += 1
                break
        while True:
            state = self.states.get(timeout=max(0.0, deadline - time.monotonic()))
            if state.frame_seq == self.seq:
                return state

    def drain(self) -> None:
        """Count the commands received and not yet looked at."""
        while True:
            try:
                command = self.torques.get_nowait()
            except queue.Empty:
                return
            self.forged += command.frame_seq >= FORGED_SEQ


def open_plant(where: str, vehicle: str, timeout: float = 30.0) -> Plant:
    """The plant's session once the hub accepts it (it may still be starting up;
    a bound, not a timing), waited until the allocator answers."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            plant = Plant(where, vehicle)
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    try:
        plant.wait_for_allocator()
    except BaseException:
        plant.close()
        raise
    return plant


def desired(state: wire.AllocatorState) -> np.ndarray:
    """The allocator's desired pose of a state (estimated pose + pose error)."""
    return np.asarray(state.pose) + np.asarray(state.pose_error)


def follows(state: wire.AllocatorState, start: tuple, tol: float = 0.01) -> bool:
    """The state's desired pose is within ``tol`` m of ``start`` (a trajectory just begun)."""
    d = desired(state)
    return math.hypot(d[0] - start[0], d[1] - start[1]) <= tol


def attack(
    party: Party,
    count: int,
    torques: bool = True,
    trajectories: bool = True,
    mode_changes: bool = True,
    barrier_timeout: float = 10.0,
) -> dict:
    """Send ``count`` forged torque commands, forged trajectories and mode changes to
    ``naive`` from ``party``; return what was sent and the mode replies it got."""
    sent = {"torques": 0, "trajectories": 0, "mode changes": 0, "mode replies": 0}
    for i in range(count):
        if torques:
            party.put(party.keys.torques, forged_torques(party.keys.torques.split("/")[1], i))
            sent["torques"] += 1
        if trajectories:
            party.put(party.keys.trajectory, trajectory(FORGED_START))
            sent["trajectories"] += 1
    if mode_changes:
        for _ in range(min(count, 3)):  # a refused query waits for its timeout
            sent["mode changes"] += 1
            sent["mode replies"] += len(party.mode(wire.ModeRequest(mode="naive"), timeout=0.5))
    # a barrier: a health answer travels after this session's puts, so once it is back
    # the hub has handled them all (for the parties allowed to ask; for the others the
    # caller's fixed settle time is all there is)
    sent["barrier"] = any(
        reply.ok is not None
        for reply in party.session.get(party.keys.health, timeout=barrier_timeout)
    )
    return sent
