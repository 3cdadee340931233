"""What the allocator node does with its inputs, without the network: shared by the
node (:mod:`allocator.service.node`) and offline replay
(:mod:`allocator.recording.replay`), so a replay of a recording makes the node's decisions.

:class:`FrameHandler` accepts or rejects encoder frames (vehicle, seq, stamp), keeps
the trajectory and its time base, steps the controller, switches modes, starts over
when the plant restarts, holds the vehicle when it joined a running plant, and
counts all of it in a :class:`~allocator.service.health.Health`. The rules are those of
docs/service.md ("What the allocator node does").
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from allocator import wire
from allocator.control.controller import Controller, PeriodOutput
from allocator.control.modes import ControllerMode
from allocator.control.reference import Reference
from allocator.control.trajectory import Trajectory
from allocator.errors import PcvError
from allocator.service.health import CounterKind, Health
from allocator.service.node_config import NodeConfig

log = logging.getLogger("pcv.node")

REFERENCE_CLOCKS = ("stamp", "seq")
#: [s] a seq or stamp step beyond this is a jump: the frame is held until the next
#: one follows it (then it is taken) or the frames go on without it (a glitch,
#: dropped). Also the first frame of a node that joins a running plant, and a frame
#: that goes back as a restarted plant's would, when the plant's token did not say so.
JUMP = 0.05
#: [s] after a silence longer than this the estimator starts over from its pose (its
#: window and the slip memory span the silence); and a plant whose clock is past this
#: at the node's first frame was running before it: the node holds the vehicle
MAX_GAP = 1.0
#: [s] + [-] how far a frame's stamp step may be from its seq step times the period:
#: ``|dstamp - dseq * period| <= JUMP + CLOCK_RATE_TOLERANCE * max(dstamp, dseq * period)``.
#: A plant counts seq per control period from 0 at reset and stamps its clock from 0
#: (pcv_proto/pcv.proto), so both steps are the same time; JUMP covers the jitter of a
#: plant clock, 1 % a plant clock running off the nominal period over a long silence.
#: A frame beyond it is rejected (``seq jump disagrees with its stamp jump``): a burst
#: of frames far ahead in seq with small stamp steps cannot take the node over.
CLOCK_RATE_TOLERANCE = 0.01


class FrameHandler:
    """The allocator's decisions for one vehicle.

    Args:
        config: what the node runs (:class:`~allocator.service.node_config.NodeConfig`).
        health: where rejections and events are counted.
        reference_clock: the trajectory's time: ``"stamp"`` (the frame's stamp, the
            node) or ``"seq"`` (seq times the period: the in-process experiment loop,
            for replaying its recordings bit for bit).

    Attributes:
        mode, settings: in effect.
        controller: the :class:`~allocator.control.controller.Controller`.
        last_seq: the seq of the last answered frame (None: none since the start).
        compute: wall time of the last controller step [s].
    """

    def __init__(self, config: NodeConfig, health: Health, reference_clock: str = "stamp"):
        if reference_clock not in REFERENCE_CLOCKS:
            raise ValueError(
                f"reference_clock: one of {REFERENCE_CLOCKS}. Got: {reference_clock!r}"
            )
        self.config, self.health = config, health
        self.reference_by_seq = reference_clock == "seq"
        self.mode, self.settings = config.mode, config.settings
        self.controller = Controller.from_settings(
            config.vehicle, config.mode, config.settings, pose=config.start_pose
        )
        self.compute = 0.0
        self._watchdog_seen = False
        self._plant_lost = False  # its token went away since the last frame
        self._plant_token_seen = False  # a plant's token has come or gone since the start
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
        self._held: wire.EncoderFrame | None = None  # a frame waiting for the next

    def _reject(self, kind: CounterKind, reason: str, detail: object) -> None:
        self.health.count(kind, reason, detail)

    # ------------------------------------------------------------ frames

    def frame(self, frame: wire.EncoderFrame) -> PeriodOutput | None:
        """The controller's output for ``frame``, or None when it is rejected or held
        (counted; docs/service.md, "What the allocator node does"):

        - another vehicle; a seq not above the last answered one or a stamp not above
          its stamp (duplicate, stale, out of order);
        - a frame whose seq step and stamp step are not the same time
          (:meth:`agrees`: a burst far ahead in seq with small stamp steps would lock
          the real plant out, issue 14);
        - a frame that jumps (:meth:`jumps`: more than ``JUMP`` ahead, the first frame
          of a node joining a running plant, or a restarted plant's frame when its
          token did not go away) is held until the next frame follows it;
        - refused by the controller.
        """
        if frame.vehicle != self.config.vehicle_id:
            self._reject(CounterKind.ENCODERS, "another vehicle", frame.vehicle)
            return None
        held, self._held = self._held, None
        confirmed = held is not None and self._follows(held, frame)
        last = self.last_seq
        if last is not None and frame.seq <= last:
            if confirmed and held is not None and self._restarted(held):
                self._start_over(f"frame {held.seq} went back, {frame.seq} followed it")
            elif self._restarted(frame) and self._plant_lost:
                self._start_over(f"frame {frame.seq} (stamp {frame.stamp:g} s) went back")
            elif self._restarted(frame):
                self._held = frame
                self._reject(
                    CounterKind.ENCODERS,
                    "restart held for confirmation",
                    f"seq {frame.seq}, stamp {frame.stamp:g} s",
                )
                return None
            else:
                self._held = held  # a stale frame does not decide about a held one
                reason = "duplicate seq" if frame.seq == last else "stale seq"
                self._reject(CounterKind.ENCODERS, reason, f"seq {frame.seq}, last {last}")
                return None
            last = None
        elif last is not None and frame.stamp <= self._last_stamp:
            self._held = held
            self._reject(
                CounterKind.ENCODERS,
                "stamp not increasing",
                f"stamp {frame.stamp}, last {self._last_stamp}",
            )
            return None
        if last is not None and not self.agrees(frame):
            self._held = held  # nor does a frame that cannot be the plant's
            self._reject(
                CounterKind.ENCODERS,
                "seq jump disagrees with its stamp jump",
                f"seq {last} -> {frame.seq} ({(frame.seq - last) * self.config.period:g} s), "
                f"stamp {self._last_stamp:g} -> {frame.stamp:g} s",
            )
            return None
        if self.jumps(frame) and not confirmed:
            if held is not None:
                self.health.count(
                    CounterKind.GLITCH, "a held frame not followed, dropped", f"seq {held.seq}"
                )
            self._held = frame
            self._reject(
                CounterKind.ENCODERS,
                "jump held for confirmation",
                f"seq {last} -> {frame.seq}, stamp {frame.stamp:g} s",
            )
            return None
        if held is not None and not confirmed:
            self.health.count(
                CounterKind.GLITCH, "a held frame not followed, dropped", f"seq {held.seq}"
            )
        silence = 0.0 if last is None else (frame.seq - last) * self.config.period
        gap = 1 if last is None or silence > MAX_GAP else frame.seq - last
        joined = last is None and frame.stamp > MAX_GAP and self.trajectory is not None
        trajectory = None if joined else self.trajectory
        trajectory_start = self.trajectory_start
        if trajectory is not None and trajectory_start is None:
            trajectory_start = frame.stamp  # a replace without a start stamp
        if silence > MAX_GAP and last is not None:
            self.health.count(
                CounterKind.GAP,
                "estimator restarted after a silence",
                f"{frame.seq - last} frames after seq {last}",
                logging.INFO,
            )
            naive_pose = self.controller.naive_pose.copy()
            self.controller.reset(self.controller.estimator.pose.copy())
            self.controller.naive_pose = naive_pose
        start = time.perf_counter()
        try:
            out = self.controller.step(
                frame.positions,
                frame.rates,
                self.config.period * gap,
                self._reference(frame, trajectory, trajectory_start),
            )
        except PcvError as exc:
            self._reject(CounterKind.ENCODERS, "controller refused the frame", exc)
            return None
        self.compute = time.perf_counter() - start
        if joined:
            self.health.count(
                CounterKind.RESTART,
                "joined a running plant",
                f"first frame seq {frame.seq}, stamp {frame.stamp:g} s; holding "
                "the pose estimate until a trajectory arrives",
            )
        self.trajectory, self.trajectory_start = trajectory, trajectory_start
        self.last_seq, self._last_stamp = frame.seq, frame.stamp
        self._count_events(frame, out)
        return out

    def jumps(self, frame: wire.EncoderFrame) -> bool:
        """``frame`` needs the next frame to follow it before it is taken: more than
        ``JUMP`` past the last answered one (seq or stamp), or, as the first frame,
        more than ``JUMP`` into a plant's run (a node joining a running plant)."""
        last, limit = self.last_seq, JUMP / self.config.period
        if last is None:
            return frame.seq > limit or frame.stamp > JUMP
        return frame.seq - last > limit or frame.stamp - self._last_stamp > JUMP

    def agrees(self, frame: wire.EncoderFrame) -> bool:
        """``frame``'s seq step from the last answered frame, times the period, is its
        stamp step within ``JUMP + CLOCK_RATE_TOLERANCE * step`` (True with no last
        frame). Every frame within ``JUMP`` in both agrees."""
        return self._agrees(frame.seq, frame.stamp)

    def _agrees(self, seq: int, stamp: float) -> bool:
        last = self.last_seq
        if last is None:
            return True
        by_seq = (seq - last) * self.config.period
        by_stamp = stamp - self._last_stamp
        return abs(by_stamp - by_seq) <= JUMP + CLOCK_RATE_TOLERANCE * max(by_seq, by_stamp)

    def follows_on(self, seq: int, stamp: float) -> bool:
        """A frame with ``seq`` and ``stamp`` [s] (read from its header, not yet decoded)
        is newer than the last answered one and its seq step agrees with its stamp
        step: the frames the input budget keeps first (a burst of forged frames far
        ahead cannot crowd the plant's own frame out)."""
        last = self.last_seq
        return last is None or (
            seq > last and stamp > self._last_stamp and self._agrees(seq, stamp)
        )

    def in_sequence(self, frame: wire.EncoderFrame) -> bool:
        """``frame`` would be taken at once (newer than the last, not a jump)."""
        last = self.last_seq
        return (
            frame.vehicle == self.config.vehicle_id
            and not self.jumps(frame)
            and (last is None or (frame.seq > last and frame.stamp > self._last_stamp))
        )

    def _restarted(self, frame: wire.EncoderFrame) -> bool:
        """``frame`` goes back as a restarted plant's first frames do: below the last
        answered seq, and seq 0 or a stamp more than ``MAX_GAP`` behind the last."""
        last = self.last_seq
        return (
            last is not None
            and frame.seq < last
            and (frame.seq == 0 or frame.stamp < self._last_stamp - MAX_GAP)
        )

    def _follows(self, held: wire.EncoderFrame, frame: wire.EncoderFrame) -> bool:
        """``frame`` comes right after ``held`` (within ``JUMP``, seq and stamp)."""
        return (
            0 < (frame.seq - held.seq) * self.config.period <= JUMP
            and 0 < frame.stamp - held.stamp <= JUMP
        )

    def skip(self, frame: wire.EncoderFrame, newest: int, repeated: bool = False) -> None:
        """Count a frame in sequence left unanswered because frame ``newest`` of the
        same batch was answered instead (the node fell behind); ``repeated``: its seq
        came earlier in the batch too."""
        if frame.seq == newest or repeated:
            self._reject(CounterKind.ENCODERS, "duplicate seq", f"seq {frame.seq}")
        else:
            self._reject(
                CounterKind.ENCODERS,
                "superseded by a newer frame",
                f"seq {frame.seq}, newest {newest}",
            )

    def _reference(
        self, frame: wire.EncoderFrame, trajectory: Trajectory | None, start: float | None
    ) -> Reference:
        if trajectory is None:
            return Reference(self.hold_pose, np.zeros(3), np.zeros(3))
        assert start is not None  # set with the trajectory (handle)
        now = frame.seq * self.config.period if self.reference_by_seq else frame.stamp
        return trajectory.reference(max(0.0, now - start))

    def _count_events(self, frame: wire.EncoderFrame, out: PeriodOutput) -> None:
        """Health counters of one answered frame: fallbacks, compute over the period,
        the plant's watchdog tripping (counted once per trip)."""
        allocation = out.allocation
        if allocation.fallback:
            self.health.count(CounterKind.FALLBACK, allocation.status, allocation.detail)
        if self.compute > self.config.period:
            self.health.count(
                CounterKind.DEADLINE,
                "compute over the period",
                f"{1e3 * self.compute:.3f} ms",
                logging.INFO,
            )
        tripped = bool(np.any(frame.flags.watchdog_tripped))
        if tripped and not self._watchdog_seen:
            self.health.count(CounterKind.PLANT, "watchdog tripped", f"frame {frame.seq}")
        self._watchdog_seen = tripped

    # ------------------------------------------------------------ other inputs

    def trajectory_update(self, update: wire.TrajectoryUpdate) -> bool:
        """Apply a replace or append; False (counted) if it cannot be applied, or if a
        replace starts farther than ``max_start_distance`` (or ``max_start_heading``)
        from the pose the law feeds back (issue 14: a trajectory 50 m away passed
        every check and drove the vehicle there at its top speed). An append
        continues the current trajectory, which passed this check."""
        try:
            trajectory = update.apply(self.trajectory)
        except PcvError as exc:
            self._reject(CounterKind.TRAJECTORY, "cannot apply", exc)
            return False
        if update.action == wire.TrajectoryAction.REPLACE:
            far = self._start_too_far(trajectory.start_pose)
            if far:
                self._reject(CounterKind.TRAJECTORY, "start too far from the pose estimate", far)
                return False
            self.trajectory_start = update.start_stamp  # None: the next frame's stamp
        self.trajectory = trajectory
        log.info(
            "trajectory %s: %d segment(s), %.3g s",
            update.action,
            len(trajectory.segments),
            trajectory.duration,
        )
        return True

    def _start_too_far(self, start: np.ndarray) -> str:
        """Why a trajectory starting at ``start`` (x, y, psi) is too far from the pose
        fed back to the law ("" if it is not)."""
        controller = self.controller
        pose = (
            controller.naive_pose
            if self.mode is ControllerMode.NAIVE
            else controller.estimator.pose
        )
        distance = math.hypot(start[0] - pose[0], start[1] - pose[1])
        heading = abs(math.remainder(start[2] - pose[2], 2.0 * math.pi))
        limit, turn = self.config.max_start_distance, self.config.max_start_heading
        if not distance <= limit:
            return f"start {distance:.3g} m from the pose estimate, at most {limit:g} m"
        if not heading <= turn:
            return (
                f"start heading {math.degrees(heading):.3g} deg from the estimate's, "
                f"at most {math.degrees(turn):g} deg"
            )
        return ""

    def switch(self, request: wire.ModeRequest) -> None:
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
        (:meth:`plant_seen`, or a frame that goes back as a restarted plant's do)."""
        self.health.count(CounterKind.PLANT, "lost", self.config.vehicle_id, logging.INFO)
        self._plant_lost = self.last_seq is not None
        self._plant_token_seen = True

    def plant_seen(self) -> None:
        """A plant declared its token: after a token loss, or as the first token since
        the node started, the plant starts a run and the node starts over (frames
        before a first token, e.g. one forged frame to an idle node, are not its:
        kept, they made the plant's frame 0 a restart held for confirmation and the
        lockstep plant failed there, issue 14). A node that joined a running plant
        saw no token declared (no history), so its frames are kept."""
        first, self._plant_token_seen = not self._plant_token_seen, True
        if self._plant_lost:
            self._start_over("a plant declared its token again")
        elif first and (self.last_seq is not None or self._held is not None):
            self._start_over("the first plant declared its token: earlier frames not its")

    def _start_over(self, why: str) -> None:
        log.info(
            "plant restarted (%s) after frame %s: resetting the estimator and the trajectory",
            why,
            self.last_seq,
        )
        self.health.count(CounterKind.RESTART, "plant restarted", why, logging.INFO)
        self.restart()
        self._plant_lost = False
