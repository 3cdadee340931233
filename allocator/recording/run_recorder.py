"""Records an in-process run, period by period (the ``on_step`` hook of
:func:`pcv_sim.experiment.run_mode`)."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocator import wire
from allocator.control.modes import ControllerMode
from allocator.control.period import PeriodOutput
from allocator.evaluation.metrics import tracking_error
from allocator.recording.writer import RecordingWriter, config_attachments

log = logging.getLogger("pcv.record")


class RunRecorder:
    """Records an in-process run: the ``on_step`` hook of :func:`pcv_sim.experiment.run_mode`.

    Per control period it writes the frame fed to the controller, the command and
    state answering it, the truth of the next frame and the three poses, then
    flushes. :attr:`write_time` holds the wall time of each call [s].

    Args:
        experiment: a :class:`pcv_sim.experiment.Experiment` (only its attributes are used).
        mode: the controller mode of the run.
        path: the MCAP file.
        vehicle: vehicle id of the topics.
        compress: see :class:`RecordingWriter`.
    """

    def __init__(
        self,
        experiment: Any,  # a pcv_sim.experiment.Experiment (this layer does not import pcv_sim)
        mode: ControllerMode | str,
        path: str | Path,
        vehicle: str = "pcv-1",
        compress: bool = False,
    ) -> None:
        attachments, info = config_attachments(experiment.path)
        period = experiment.plant_config.control_period
        info.update(
            source="inproc",
            mode=mode,
            solver=experiment.settings.solver,
            control_period=repr(period),
            reference_clock="seq",
            seed=experiment.seed,
            duration=repr(experiment.duration),
            experiment=experiment.name,
            gains=json.dumps(
                {
                    "kp": list(map(float, experiment.settings.gains.kp)),
                    "kd": list(map(float, experiment.settings.gains.kd)),
                }
            ),
        )
        self.vehicle, self.solver = vehicle, experiment.settings.solver
        self.mode = ControllerMode(mode)  # the pcv options and configs checked the name
        self.trajectory = experiment.trajectory
        self.writer = RecordingWriter(path, vehicle, info, attachments, compress)
        self.write_time: list[float] = []
        # (stamp, pose) of the newest truth
        self._last_truth: tuple[float, NDArray[np.float64]] | None = None

    def __call__(self, k: int, frame: Any, out: PeriodOutput, next_frame: Any, truth: Any) -> None:
        """Record period ``k``: ``frame`` fed to the controller, its output ``out``, the
        plant's ``next_frame`` and the ``truth`` at it (pcv_sim.plant.EncoderFrame and
        PlantTruth: this layer does not import pcv_sim)."""
        begin = time.perf_counter()
        write, vehicle = self.writer.write_value, self.vehicle
        if k == 0:
            write(
                "trajectory",
                wire.TrajectoryUpdate.from_trajectory(self.trajectory, 0.0),
                frame.stamp,
            )
        seq, stamp = frame.seq, frame.stamp
        write(
            "encoders",
            wire.EncoderFrame(vehicle, seq, stamp, frame.positions, frame.rates, frame.flags),
            stamp,
            seq,
        )
        write(
            "torques",
            wire.TorqueCommand.from_period(vehicle, seq, stamp, self.mode, out),
            stamp,
            seq,
        )
        desired = out.pose + out.control.pose_error
        error = None
        if self._last_truth is not None and self._last_truth[0] == stamp:
            error = float(tracking_error(desired, self._last_truth[1]))
        write(
            "state",
            wire.AllocatorState.from_period(
                vehicle, seq, stamp, self.mode, self.solver, out, tracking_error=error
            ),
            stamp,
            seq,
        )
        self.writer.write_pose("estimated_pose", stamp, out.pose, seq)
        self.writer.write_pose("desired_pose", stamp, desired, seq)
        write(
            "truth",
            wire.GroundTruth(
                vehicle,
                next_frame.seq,
                next_frame.stamp,
                truth.pose,
                truth.twist,
                truth.contact_slip,
                truth.mu,
            ),
            next_frame.stamp,
            next_frame.seq,
        )
        self.writer.write_pose("truth_pose", next_frame.stamp, truth.pose, next_frame.seq)
        self._last_truth = (next_frame.stamp, truth.pose)
        self.writer.flush()
        self.write_time.append(time.perf_counter() - begin)

    def close(self) -> None:
        self.writer.close()


def mode_path(path: str | Path, mode: str, modes: Iterable[str]) -> Path:
    """The file of ``mode`` for ``--record FILE``: FILE itself for one mode, else
    ``<stem>-<mode><suffix>`` beside it."""
    path = Path(path)
    if len(list(modes)) == 1:
        return path
    return path.with_name(f"{path.stem}-{mode}{path.suffix or '.mcap'}")
