"""What the allocator node does with its inputs, without the network: shared by the
node (:mod:`allocator.node`) and offline replay (:mod:`allocator.replay`), so a replay
of a recording makes the node's decisions.

:class:`FrameHandler` accepts or rejects encoder frames (vehicle, seq, stamp), keeps
the trajectory and its time base, steps the controller, switches modes, starts over
when the plant restarts, holds the vehicle when it joined a running plant, and
counts all of it in a :class:`~allocator.health.Health`. The rules are those of
docs/service.md ("What the allocator node does").
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from . import messages
from .control import Reference
from .controller import Controller, PeriodOutput
from .errors import PcvError
from .health import Health

if TYPE_CHECKING:
    from .node import NodeConfig

log = logging.getLogger("pcv.node")

REFERENCE_CLOCKS = ("stamp", "seq")
#: [s] a seq or stamp step beyond this is a jump: the frame is held until the next
#: one confirms it (then the estimator starts over from its pose) or shows it was a
#: glitch (then it is dropped)
MAX_GAP = 1.0


class FrameHandler:
    """The allocator's decisions for one vehicle.

    Args:
        config: what the node runs (:class:`~allocator.node.NodeConfig`).
        health: where rejections and events are counted.
        reference_clock: the trajectory's time: ``"stamp"`` (the frame's stamp, the
            node) or ``"seq"`` (seq times the period: the in-process experiment loop,
            for replaying its recordings bit for bit).

    Attributes:
        mode, settings: in effect.
        controller: the :class:`~allocator.controller.Controller`.
        last_seq: the seq of the last answered frame (None: none since the start).
        compute: wall time of the last controller step [s].
    """

    def __init__(self, config: NodeConfig, health: Health, reference_clock: str = "stamp"):
        if reference_clock not in REFERENCE_CLOCKS:
            raise ValueError(f"reference_clock: one of {REFERENCE_CLOCKS}. Got: {reference_clock!r}")
        self.config, self.health = config, health
        self.reference_by_seq = reference_clock == "seq"
        self.mode, self.settings = config.mode, config.settings
        self.controller = Controller.from_settings(config.vehicle, config.mode, config.settings,
                                                   pose=config.start_pose)
        self.compute = 0.0
        self._watchdog_seen = False
        self._plant_lost = False  # its token went away since the last frame
        self.restart()

    def restart(self) -> None:
        """The state of a node that has seen no frame: controller at the start pose,
        the configured trajectory from plant stamp 0."""
        config = self.config
        self.controller.reset(config.start_pose)
        self.trajectory = config.trajectory
        self.trajectory_start: float | None = 0.0 if config.trajectory is not None else None
        self.hold_pose = np.asarray(config.start_pose, dtype=float)
        self.last_seq: int | None = None
        self._last_stamp = -math.inf
        self._jump: messages.EncoderFrame | None = None  # a frame far past the last

    def _reject(self, kind: str, reason: str, detail) -> None:
        self.health.count(f"{kind}: {reason}", detail)

    # ------------------------------------------------------------ frames

    def frame(self, frame: messages.EncoderFrame) -> PeriodOutput | None:
        """The controller's output for ``frame``, or None when it is rejected
        (another vehicle, seq not above the last, stamp not increasing, a jump not yet
        confirmed, refused by the controller; counted). A rejected frame changes
        nothing but the counters (and the jump it may start)."""
        if frame.vehicle != self.config.vehicle_id:
            return self._reject("encoders", "another vehicle", frame.vehicle)
        last = self.last_seq
        if self._plant_lost and last is not None and frame.seq <= last and (
                frame.seq == 0 or frame.stamp < self._last_stamp - MAX_GAP):
            self._start_over(f"frame {frame.seq} (stamp {frame.stamp:g} s) after the plant "
                             "was lost")
            last = None
        if last is not None and frame.seq <= last:
            reason = "duplicate seq" if frame.seq == last else "stale seq"
            return self._reject("encoders", reason, f"seq {frame.seq}, last {last}")
        if frame.stamp <= self._last_stamp:
            return self._reject("encoders", "stamp not increasing",
                                f"stamp {frame.stamp}, last {self._last_stamp}")
        gap = 1 if last is None else frame.seq - last
        resumed = False
        if self.jumps(frame):
            if not self._confirms_jump(frame):
                self._jump = frame
                return self._reject("encoders", "jump held for confirmation",
                                    f"seq {last} -> {frame.seq}, stamp {self._last_stamp:g} -> "
                                    f"{frame.stamp:g} s")
            resumed, gap = True, 1
        elif self._jump is not None:
            self.health.count("encoders: jump not confirmed (a glitch)", f"seq {self._jump.seq}")
        self._jump = None
        joined = last is None and frame.seq > 0 and self.trajectory is not None
        trajectory = None if joined else self.trajectory
        trajectory_start = self.trajectory_start
        if trajectory is not None and trajectory_start is None:
            trajectory_start = frame.stamp  # a replace without a start stamp
        if resumed:
            # the window and the slip memory span the silence; integrating the current
            # twist over it would be a guess: start over from the pose estimate
            self.health.count("encoders: resumed after a gap",
                              f"{frame.seq - last} frames after seq {last}", logging.INFO)
            naive_pose = self.controller.naive_pose.copy()
            self.controller.reset(self.controller.estimator.pose.copy())
            self.controller.naive_pose = naive_pose
        start = time.perf_counter()
        try:
            out = self.controller.step(frame.positions, frame.rates, self.config.period * gap,
                                       self._reference(frame, trajectory, trajectory_start))
        except PcvError as exc:
            return self._reject("encoders", "controller refused the frame", exc)
        self.compute = time.perf_counter() - start
        if joined:
            self.health.count("restart: joined a running plant", f"first frame seq {frame.seq}; "
                              "holding the pose estimate until a trajectory arrives")
        self.trajectory, self.trajectory_start = trajectory, trajectory_start
        self.last_seq, self._last_stamp = frame.seq, frame.stamp
        self._count_events(frame, out)
        return out

    def jumps(self, frame: messages.EncoderFrame) -> bool:
        """``frame`` is more than ``MAX_GAP`` past the last answered one, in seq or in
        stamp (it will be held for confirmation, or it confirms a held one)."""
        last = self.last_seq
        return last is not None and ((frame.seq - last) * self.config.period > MAX_GAP
                                     or frame.stamp - self._last_stamp > MAX_GAP)

    def _confirms_jump(self, frame: messages.EncoderFrame) -> bool:
        """``frame`` follows the frame that jumped (within ``MAX_GAP`` of it): the
        plant really went on after a silence, it was not one glitched frame."""
        held = self._jump
        return (held is not None and 0 < (frame.seq - held.seq) * self.config.period <= MAX_GAP
                and 0 < frame.stamp - held.stamp <= MAX_GAP)

    def skip(self, frame: messages.EncoderFrame, newest: int) -> None:
        """Reject a frame of a batch that also holds frame ``newest`` (the one
        answered), by the reasons :meth:`frame` would give."""
        last = self.last_seq
        if frame.seq == newest or frame.seq == last:
            self._reject("encoders", "duplicate seq", f"seq {frame.seq}")
        elif last is not None and frame.seq < last:
            self._reject("encoders", "stale seq", f"seq {frame.seq}, last {last}")
        elif frame.seq > newest:
            self._reject("encoders", "jump dropped beside frames in sequence",
                         f"seq {frame.seq}, answered {newest}")
        else:
            self._reject("encoders", "superseded by a newer frame",
                         f"seq {frame.seq}, newest {newest}")

    def _reference(self, frame: messages.EncoderFrame, trajectory, start: float | None) -> Reference:
        if trajectory is None:
            return Reference(self.hold_pose, np.zeros(3), np.zeros(3))
        now = frame.seq * self.config.period if self.reference_by_seq else frame.stamp
        return trajectory.reference(max(0.0, now - start))

    def _count_events(self, frame: messages.EncoderFrame, out: PeriodOutput) -> None:
        """Health counters of one answered frame: fallbacks, compute over the period,
        the plant's watchdog tripping (counted once per trip)."""
        allocation = out.allocation
        if allocation.status.startswith("fallback"):
            self.health.count(f"fallback: {allocation.status}", allocation.detail)
        if self.compute > self.config.period:
            self.health.count("deadline: compute over the period",
                              f"{1e3 * self.compute:.3f} ms", logging.INFO)
        tripped = bool(np.any(frame.flags.watchdog_tripped))
        if tripped and not self._watchdog_seen:
            self.health.count("plant: watchdog tripped", f"frame {frame.seq}")
        self._watchdog_seen = tripped

    # ------------------------------------------------------------ other inputs

    def trajectory_update(self, update: messages.TrajectoryUpdate) -> bool:
        """Apply a replace or append; False (counted) if it cannot be applied."""
        try:
            trajectory = update.apply(self.trajectory)
        except PcvError as exc:
            self._reject("trajectory", "cannot apply", exc)
            return False
        if update.action == "replace":
            self.trajectory_start = update.start_stamp  # None: the next frame's stamp
        self.trajectory = trajectory
        log.info("trajectory %s: %d segment(s), %.3g s", update.action, len(trajectory.segments),
                 trajectory.duration)
        return True

    def switch(self, request: messages.ModeRequest) -> None:
        """Switch to the requested mode, solver and gains, all or nothing, from the
        next frame. The estimator (pose, slip window) carries over; the allocator
        starts without memory.

        Raises:
            PcvError: the request is refused (unknown mode or solver, bad gains).
        """
        mode = request.mode or self.mode
        settings = self.settings
        if request.solver is not None:
            settings = dataclasses.replace(settings, solver=request.solver)
        if request.gains is not None:
            settings = dataclasses.replace(settings, gains=request.gains)
        self.controller.switch_settings(mode, settings)
        self.mode, self.settings = mode, settings

    def plant_lost(self) -> None:
        """The plant's token went away. Not a reset yet: the last frames of a plant
        that stops may arrive after it; the node starts over when a plant comes back
        (:meth:`plant_seen`, or a frame not above the last answered one)."""
        self.health.count("plant: lost", self.config.vehicle_id, logging.INFO)
        self._plant_lost = self.last_seq is not None

    def plant_seen(self) -> None:
        """A plant declared its token."""
        if self._plant_lost:
            self._start_over("a plant declared its token again")

    def _start_over(self, why: str) -> None:
        log.info("plant restarted (%s) after frame %s: resetting the estimator and the "
                 "trajectory", why, self.last_seq)
        self.health.count("restart: plant restarted", why, logging.INFO)
        self.restart()
        self._plant_lost = False
