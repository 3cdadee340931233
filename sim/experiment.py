"""Config-driven closed-loop experiments in one process: plant -> encoder frame ->
controller -> torques -> plant, with ground truth logged for evaluation.

An experiment file (TOML) names the vehicle, trajectory, controller settings,
plant, motor drivers, terrain, modes, seed and duration; see ``configs/paper.toml``
and docs/experiments.md. Every mode of a comparison runs on the same seed and
terrain with the same gains; only the mode differs.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from allocator.config import Table, read_toml
from allocator.control.controller import Controller
from allocator.control.modes import CONTROLLER_MODES
from allocator.control.settings import (
    ControllerSettings,
    controller_settings_from_table,
    match_encoder_noise,
)
from allocator.control.trajectory import Trajectory, trajectory_from_table
from allocator.evaluation.metrics import contact_slip_speed
from allocator.evaluation.run_record import RunRecord
from allocator.model.vehicle import Vehicle, vehicle_of_experiment
from allocator.validation import (
    MAX_DURATION,
    NAME_PATTERN,  # an experiment's name: like a vehicle id
)
from sim.motor_driver import MotorDriverConfig
from sim.oracle import ORACLE, SIM_MODES, OracleController
from sim.plant import DEFAULT_PLANT_BACKEND, PlantConfig
from sim.terrain import terrain_from_dict

if TYPE_CHECKING:
    from sim.dart_plant import DartPlant


@dataclass(frozen=True)
class Experiment:
    """A validated experiment file.

    Attributes:
        name: experiment name.
        path: the file.
        vehicle: the vehicle it names.
        trajectory: the desired trajectory (its start pose is the plant's spawn pose
            unless ``[plant] initial_pose`` says otherwise).
        settings: controller settings shared by every mode.
        modes: modes to compare, in order.
        seed: terrain and encoder-noise seed.
        duration: simulated time [s].
        plant_config: the validated ``[plant]`` table.
        motor_driver: the validated ``[motor_driver]`` table.
        terrain: the ``[terrain]`` table (validated; each plant builds its own model
            from it, since terrain models carry random state), or None for uniform.
    """

    name: str
    path: str
    vehicle: Vehicle
    trajectory: Trajectory
    settings: ControllerSettings
    modes: tuple
    seed: int
    duration: float
    plant_config: PlantConfig
    motor_driver: MotorDriverConfig
    terrain: Table | None

    def with_duration(self, duration: float) -> Experiment:
        """This experiment with another simulated time [s]."""
        return dataclasses.replace(self, duration=duration)

    def build_plant(self, backend: str = DEFAULT_PLANT_BACKEND) -> DartPlant:
        """A fresh DART plant for this experiment (imports dartpy), on the plant
        ``backend`` (``compiled`` or ``python``; bit-identical outputs)."""
        from sim.dart_plant import DartPlant

        terrain = terrain_from_dict(self.terrain) if self.terrain is not None else None
        return DartPlant(self.vehicle, self.plant_config, self.motor_driver, terrain, backend)


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment file.

    Raises:
        ConfigError: naming the file, the dotted key and the bad value.
    """
    return experiment_from_table(read_toml(path))


def experiment_from_table(root: Table) -> Experiment:
    """Validate an experiment file's parsed root table (:func:`load_experiment`; a
    campaign's runs are its experiment files with some keys replaced,
    :mod:`sim.campaign.spec`). Relative paths in it (the vehicle) are relative to
    ``root.path``.

    Raises:
        ConfigError: naming the file, the dotted key and the bad value.
    """
    path = root.path
    root.reject_unknown(
        {
            "name",
            "vehicle",
            "duration",
            "seed",
            "modes",
            "controller",
            "trajectory",
            "plant",
            "motor_driver",
            "terrain",
            "service",  # the allocator node's (allocator/service/node_config.py)
        }
    )
    vehicle = vehicle_of_experiment(root)
    trajectory = trajectory_from_table(root.table("trajectory"))
    modes = root.raw("modes", list(CONTROLLER_MODES))
    if (
        not isinstance(modes, list)
        or not modes
        or any(m not in SIM_MODES for m in modes)
        or len(set(modes)) != len(modes)
    ):
        raise root.error(
            "modes", f"must be a list of distinct modes among {', '.join(SIM_MODES)}", modes
        )
    duration = root.number(
        "duration", trajectory.duration, low=0.0, strict_low=True, high=MAX_DURATION
    )
    name = root.string("name", Path(path).stem)
    if "name" in root and (not NAME_PATTERN.fullmatch(name) or set(name) == {"."}):
        raise root.error(
            "name",
            f"must match {NAME_PATTERN.pattern} (it names the results folder), not . or ..",
            name,
        )
    plant_table = root.table("plant", required=False)
    plant_config = PlantConfig.from_dict(plant_table)
    if "initial_pose" not in plant_table:
        plant_config = dataclasses.replace(plant_config, initial_pose=tuple(trajectory.start_pose))
    driver = MotorDriverConfig.from_dict(root.table("motor_driver", required=False))
    terrain = root.table("terrain", required=False)
    if terrain.data:
        terrain_from_dict(terrain)  # validate now, so a bad key fails before any run starts
    settings = match_encoder_noise(
        controller_settings_from_table(root.table("controller", required=False)),
        driver.counts_per_rev or vehicle.counts_per_rev,
        driver.encoder_noise_std,
        vehicle,
    )
    return Experiment(
        name=name,
        path=str(path),
        vehicle=vehicle,
        trajectory=trajectory,
        settings=settings,
        modes=tuple(modes),
        seed=root.integer("seed", 0, low=0),
        duration=duration,
        plant_config=plant_config,
        motor_driver=driver,
        terrain=terrain if terrain.data else None,
    )


def run_mode(
    experiment: Experiment,
    mode: str,
    progress: Callable[[float], None] | None = None,
    on_step: Callable[..., None] | None = None,
) -> RunRecord:
    """Run ``mode`` on the experiment in one process (lockstep); ``oracle``
    (:mod:`sim.oracle`) is fed the plant's truth instead of the encoder frame.

    Args:
        progress: optional callable ``progress(fraction)`` called about 100 times.
        on_step: optional callable ``on_step(k, frame, out, next_frame, truth)`` after
            each period, outside the timed loop body (``step_time``): the encoder frame
            fed to the controller, its :class:`~allocator.control.controller.PeriodOutput`, the
            plant's next frame and the truth at that frame (e.g. a recorder,
            :class:`allocator.recording.run_recorder.RunRecorder`).
    """
    start_wall = time.perf_counter()
    plant = experiment.build_plant()
    try:
        frame = plant.reset(experiment.seed)
        period = plant.config.control_period
        controller: Controller | OracleController
        if mode == ORACLE:
            controller = OracleController(experiment.vehicle, experiment.settings, plant.truth)
        else:
            controller = Controller.from_settings(
                experiment.vehicle, mode, experiment.settings, pose=experiment.trajectory.start_pose
            )
        steps = round(experiment.duration / period)
        log = {
            key: np.empty((steps, *shape))
            for key, shape in (
                ("desired", (3,)),
                ("actual", (3,)),
                ("estimated", (3,)),
                ("slip", (8,)),
                ("contact_slip", (4,)),
                ("torques", (8,)),
                ("solve_time", ()),
                ("subset", (8,)),
            )
        }
        statuses: dict[str, int] = {}
        report_every = max(1, steps // 100)
        step_time = np.empty(steps)
        reference = experiment.trajectory.reference(0.0)
        for k in range(steps):
            fed = frame
            begin = time.perf_counter()
            out = controller.step(frame.positions, frame.rates, period, reference)
            frame = plant.step(out.torques)
            truth = plant.truth()
            reference = experiment.trajectory.reference((k + 1) * period)  # also the next command's
            step_time[k] = time.perf_counter() - begin
            log["desired"][k] = reference.pose
            log["actual"][k] = truth.pose
            log["estimated"][k] = out.pose
            log["slip"][k] = out.estimate.slip
            log["contact_slip"][k] = contact_slip_speed(truth.contact_slip)
            log["torques"][k] = out.torques
            log["solve_time"][k] = out.allocation.solve_time
            log["subset"][k] = out.estimate.subset
            status = out.allocation.status
            statuses[status] = statuses.get(status, 0) + 1
            if on_step is not None:
                on_step(k, fed, out, frame, truth)
            if progress is not None and k % report_every == 0:
                progress(k / steps)
    finally:
        plant.close()
    return RunRecord(
        mode,
        np.arange(1, steps + 1, dtype=np.float64) * period,
        log["desired"],
        log["estimated"],
        log["slip"],
        log["torques"],
        log["solve_time"],
        log["subset"].astype(bool),
        statuses,
        wall=time.perf_counter() - start_wall,
        actual=log["actual"],
        contact_slip=log["contact_slip"],
        step_time=step_time,
    )


def record_run(
    experiment: Experiment,
    mode: str,
    path: str | Path,
    progress: Callable[[float], None] | None = None,
    compress: bool = False,
    vehicle: str = "pcv-1",
) -> RunRecord:
    """:func:`run_mode`, recorded to the MCAP file ``path``
    (:class:`allocator.recording.run_recorder.RunRecorder`; needs the ``[record]`` extra)."""
    from allocator.recording.run_recorder import RunRecorder

    recorder = RunRecorder(experiment, mode, path, vehicle, compress)
    try:
        return run_mode(experiment, mode, progress, on_step=recorder)
    finally:
        recorder.close()
