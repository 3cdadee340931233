"""Offline replay of a recording: its encoder frames and trajectory through any mode.

::

    pcv replay run.mcap --mode qp [--solver osqp] [--out replay.mcap] [--json FILE]
    pcv replay run.mcap --compare pinv,qp

The recorded :class:`~allocator.wire.codec.EncoderFrame` and trajectory messages are
fed, in file order, to a fresh :class:`~allocator.control.controller.Controller` as the
allocator node feeds them (:mod:`allocator.service.node`): trajectory replace and append,
``dt`` = control period times the seq step, frames whose seq or stamp does not
increase skipped and counted. No plant runs: the torques change nothing that
follows, so the replayed torques answer "what would this mode have commanded on
these encoder readings".

The controller is rebuilt from the recording: the attached experiment and vehicle
files (:mod:`allocator.recording.writer`) or ``config``, its ``[controller]`` settings, the
``[trajectory]`` the node starts with and ``[plant] control_period``. The reference
time is ``seq * period`` for an in-process recording (``reference_clock = "seq"``,
as :func:`pcv_sim.experiment.run_mode` computes it) and the frame stamp for a Zenoh one
(as the node does). A replay of an in-process recording in its own mode gives its
torques back to rounding (tests/recording/test_replay.py checks 1e-9 N m).

This module never imports ``pcv_sim`` or dartpy.
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from allocator import wire
from allocator.control.modes import CONTROLLER_MODES
from allocator.errors import PcvError, UnknownModeError
from allocator.evaluation.metrics import fallback_count, solve_time_percentiles_us, torque_rms
from allocator.evaluation.run_record import RunRecord, record_of_states
from allocator.recording.reader import Recording, read_recording, recorded_mode
from allocator.recording.writer import (
    EXPERIMENT_ATTACHMENT,
    METADATA_NAME,
    VEHICLE_ATTACHMENT,
    RecordingError,
    RecordingWriter,
)
from allocator.service.frame_rules import FrameHandler
from allocator.service.health import CounterKind, Health
from allocator.service.node import NodeConfig
from allocator.service.node_config import load_node_config
from allocator.wire import MessageKind

log = logging.getLogger("pcv.replay")

REPLAY_METADATA = "pcv.replay"


def _materialize(recording: Recording, folder: Path) -> Path:
    """Write the attached experiment and vehicle files under ``folder``, laid out so
    that the experiment's ``vehicle`` path finds the vehicle file; return the
    experiment file's path."""
    missing = [
        name
        for name in (EXPERIMENT_ATTACHMENT, VEHICLE_ATTACHMENT)
        if name not in recording.attachments
    ]
    if missing:
        raise RecordingError(
            f"{recording.path}: no {', '.join(missing)} attached (record with "
            "--config CONFIG, or give the experiment file with --config)"
        )
    vehicle_file = Path(recording.info.get("vehicle_file", VEHICLE_ATTACHMENT))
    if vehicle_file.is_absolute():
        raise RecordingError(
            f"{recording.path}: the experiment names its vehicle by an absolute "
            f"path ({vehicle_file}); give the experiment file with --config"
        )
    depth = sum(part == ".." for part in vehicle_file.parts)
    experiment = folder.joinpath(*(["e"] * depth), EXPERIMENT_ATTACHMENT)
    vehicle = (experiment.parent / vehicle_file).resolve()
    if not vehicle.is_relative_to(folder.resolve()):
        raise RecordingError(
            f"{recording.path}: vehicle_file {vehicle_file}: cannot be laid out; "
            "give the experiment file with --config"
        )
    for path, name in ((experiment, EXPERIMENT_ATTACHMENT), (vehicle, VEHICLE_ATTACHMENT)):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(recording.attachments[name])
    return experiment


def replay_config(
    recording: Recording, mode: str | None = None, config: str | Path | None = None
) -> NodeConfig:
    """The allocator settings of a recording (:class:`~allocator.service.node.NodeConfig`):
    from ``config`` if given, else from the attached files; ``mode`` defaults to
    :func:`recorded_mode`, then to the experiment's first mode.

    Raises:
        RecordingError: nothing attached and no ``config``; ConfigError: a bad file;
        UnknownModeError: a bad mode.
    """
    mode = mode or recorded_mode(recording)
    vehicle_id = recording.vehicle
    if config is not None:
        return load_node_config(config, vehicle_id, mode)
    with tempfile.TemporaryDirectory(prefix="pcv-replay-") as folder:
        return load_node_config(_materialize(recording, Path(folder)), vehicle_id, mode)


@dataclass
class ReplayResult:
    """One mode replayed over a recording: its run record and the comparison with the
    recorded commands; one row per answered frame.

    Attributes:
        run: the replayed :class:`~allocator.evaluation.run_record.RunRecord` (no truth:
            a replay runs no plant): time = the frame stamps [s], estimated pose,
            desired pose (estimated + pose error, in W), slip, torques [N m], solve
            times [s], subsets, statuses; wall = wall time of the replay loop [s].
        solver: the QP backend that ran.
        seq: (N,) frame seqs.
        recorded: (N, 8) the recorded command answering the same frame [N m], NaN
            where the recording has none.
        recorded_slip: (N, 8) the recorded state's slip ratios [-], NaN where none.
        iterations: (N,) solver iterations (-1 where a node's state did not arrive).
        rejected: reason -> count of frames or trajectories not used.
        states: the replayed :class:`~allocator.wire.codec.AllocatorState` per frame
            (row for row with ``seq``; None where a node's state did not arrive).
    """

    run: RunRecord
    solver: str
    seq: np.ndarray
    recorded: np.ndarray
    recorded_slip: np.ndarray
    iterations: np.ndarray
    rejected: dict
    states: list

    # the run's series, by their replay names
    mode = property(lambda self: self.run.mode)
    stamp = property(lambda self: self.run.time)  #: (N,) frame stamps [s]
    torques = property(lambda self: self.run.torques)
    slip = property(lambda self: self.run.slip)
    statuses = property(lambda self: self.run.statuses)
    solve_time = property(lambda self: self.run.solve_time)
    wall = property(lambda self: self.run.wall)

    @property
    def frames(self) -> int:
        return len(self.seq)

    @property
    def fallbacks(self) -> int:
        return fallback_count(self.statuses)

    def torque_difference(self) -> np.ndarray | None:
        """(8,) RMS of replayed minus recorded torque per joint [N m] over the frames
        with a recorded command; None if there is none."""
        known = ~np.isnan(self.recorded).any(axis=1)
        if not known.any():
            return None
        return torque_rms(self.torques[known] - self.recorded[known])

    def max_torque_difference(self) -> float | None:
        """Largest |replayed - recorded| torque over joints and frames [N m]."""
        known = ~np.isnan(self.recorded).any(axis=1)
        if not known.any():
            return None
        return float(np.abs(self.torques[known] - self.recorded[known]).max())

    def summary(self) -> dict:
        """The JSON entry of ``pcv replay --json`` (docs/recording.md)."""
        difference = self.torque_difference()
        p50, p99 = solve_time_percentiles_us(self.solve_time) if self.frames else (0.0, 0.0)
        return {
            "mode": self.mode,
            "solver": self.solver,
            "frames": self.frames,
            "frames_per_s": self.frames / self.wall if self.wall > 0 else None,
            "torque_rms_nm": torque_rms(self.torques).tolist() if self.frames else None,
            "torque_difference_rms_nm": None if difference is None else difference.tolist(),
            "torque_difference_max_nm": self.max_torque_difference(),
            "fallbacks": self.fallbacks,
            "statuses": dict(self.statuses),
            "solve_us_p50": p50,
            "solve_us_p99": p99,
            "rejected": dict(self.rejected),
        }


def replay_inputs(recording: Recording, health: Health | None = None) -> Iterator[tuple[str, Any]]:
    """The recording's encoder frames and trajectory updates in file order, as
    ``(suffix, value)``; a message that does not decode is counted in ``health`` as
    ``"<suffix>: bad message"`` and skipped."""
    for message in recording.messages:
        if message.suffix not in ("encoders", "trajectory"):
            continue
        try:
            yield message.suffix, message.value()
        except PcvError as exc:
            if health is not None:
                health.count(CounterKind(message.suffix), "bad message", exc)


def recorded_rows(recording: Recording, seqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The recorded command torques [N m] and state slip ratios [-] answering each
    frame of ``seqs``: two (N, 8) arrays, NaN rows where the recording has none."""
    nan8 = np.full(8, np.nan)
    torques = {seq: c.torques for seq, c in recording.by_seq("torques").items()}
    slip = {seq: s.slip for seq, s in recording.by_seq("state").items()}
    return (
        np.array([torques.get(seq, nan8) for seq in seqs.tolist()]),
        np.array([slip.get(seq, nan8) for seq in seqs.tolist()]),
    )


def replay(
    recording: Recording | str | Path,
    mode: str | None = None,
    solver: str | None = None,
    config: str | Path | None = None,
) -> ReplayResult:
    """Replay the recording's frames through ``mode`` (default: the recorded mode).

    Args:
        recording: a :class:`~allocator.recording.reader.Recording` or its file.
        solver: QP backend (default: the experiment's ``[controller] solver``).
        config: an experiment file to use instead of the attached one.

    Raises:
        RecordingError: no frames, or no controller settings; UnknownModeError,
        UnknownSolverError, ConfigError: bad settings.
    """
    if not isinstance(recording, Recording):
        recording = read_recording(recording)
    if mode is not None and mode not in CONTROLLER_MODES:
        raise UnknownModeError(
            f"--mode: unknown mode {mode!r}; choose one of {', '.join(CONTROLLER_MODES)}"
        )
    node = replay_config(recording, mode, config)
    if solver is not None:
        node = dataclasses.replace(node, settings=dataclasses.replace(node.settings, solver=solver))
    clock = recording.info.get("reference_clock", "stamp")
    health = Health("replay", node.vehicle_id, log)
    handler = FrameHandler(node, health, reference_clock=clock)
    rows, states = [], []
    vehicle, solver_name = node.vehicle_id, node.settings.solver
    start = time.perf_counter()
    for suffix, value in replay_inputs(recording, health):
        if suffix == "trajectory":
            handler.trajectory_update(value)
            continue
        out = handler.frame(value)
        if out is not None:
            rows.append((value.seq, value.stamp, out))
            states.append(
                wire.AllocatorState.from_period(
                    vehicle, value.seq, value.stamp, node.mode, solver_name, out
                )
            )
    wall = time.perf_counter() - start
    if not rows:
        raise RecordingError(f"{recording.path}: no encoder frame to replay")
    seqs = np.array([seq for seq, _, _ in rows], dtype=np.int64)
    recorded, recorded_slip = recorded_rows(recording, seqs)
    run = record_of_states(
        node.mode,
        np.array([stamp for _, stamp, _ in rows]),
        states,
        np.array([out.torques for _, _, out in rows]),
        wall=wall,
    )
    return ReplayResult(
        run,
        solver_name,
        seqs,
        recorded,
        recorded_slip,
        np.array([out.allocation.iterations for _, _, out in rows]),
        health.rejected(),
        states,
    )


def write_replay(recording: Recording, results: list[ReplayResult], path: str | Path) -> Path:
    """A copy of the recording (metadata, attachments, every message) with each
    result's commands and states beside the recorded ones, on
    ``pcv/<vehicle>/replay/<mode>/torques`` and ``.../state``."""
    path = Path(path)
    if path.resolve() == recording.path.resolve():
        raise RecordingError(f"{path}: the output would overwrite the recording")
    attachments = {name: ("application/toml", data) for name, data in recording.attachments.items()}
    info = {k: v for k, v in recording.info.items() if k not in ("format_version", "vehicle")}
    with RecordingWriter(path, recording.vehicle, info, attachments) as writer:
        for name, data in recording.metadata.items():
            if name != METADATA_NAME:
                writer.add_metadata(name, data)
        for result in results:
            writer.add_metadata(
                f"{REPLAY_METADATA}.{result.mode}",
                {"mode": result.mode, "solver": result.solver, "source": str(recording.path)},
            )
        for message in recording.messages:
            writer.write_raw(
                message.suffix,
                message.kind,
                message.data,
                message.log_time,
                message.publish_time,
                message.sequence,
            )
        for result in results:
            for row, state in enumerate(result.states):
                if state is None:  # a node's state that did not arrive (--to-node)
                    continue
                writer.write_value_as(
                    f"replay/{result.mode}/torques",
                    MessageKind.TORQUE_COMMAND,
                    wire.TorqueCommand(
                        state.vehicle,
                        state.frame_seq,
                        state.frame_stamp,
                        result.torques[row],
                        result.mode,
                        state.status,
                        state.fallback_reason,
                    ),
                    state.frame_stamp,
                    state.frame_seq,
                )
                writer.write_value_as(
                    f"replay/{result.mode}/state",
                    MessageKind.ALLOCATOR_STATE,
                    state,
                    state.frame_stamp,
                    state.frame_seq,
                )
    return path
