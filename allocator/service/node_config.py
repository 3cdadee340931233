"""What the allocator node runs (:class:`NodeConfig`), read from an experiment file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from allocator.config import read_toml
from allocator.control.modes import CONTROLLER_MODES, ControllerMode
from allocator.control.settings import (
    ControllerSettings,
    controller_settings_from_table,
    match_encoder_noise,
)
from allocator.control.trajectory import Trajectory, trajectory_from_table
from allocator.errors import UnknownModeError, shown
from allocator.model.vehicle import Vehicle, vehicle_of_experiment
from allocator.wire.keys import vehicle_keys

DEFAULT_VEHICLE = "pcv-1"
DEFAULT_CONTROL_PERIOD = 1e-3  # [s], the plant's default ``[plant] control_period``


@dataclass(frozen=True)
class NodeConfig:
    """What the allocator node runs.

    Attributes:
        vehicle_id: the ``<vehicle>`` of the key prefix.
        vehicle: the vehicle model.
        settings: controller settings (gains, estimator, allocator, solver).
        mode: initial controller mode.
        period: nominal control period [s]: the controller's dt per frame (times
            the seq step when frames were skipped).
        trajectory: initial trajectory (t = 0 at plant stamp 0), or None to hold
            the start pose until a trajectory arrives.
        start_pose: (x, y, psi) the estimator starts from [m, m, rad].
    """

    vehicle_id: str
    vehicle: Vehicle
    settings: ControllerSettings
    mode: ControllerMode = ControllerMode.QP
    period: float = DEFAULT_CONTROL_PERIOD
    trajectory: Trajectory | None = None
    start_pose: tuple = (0.0, 0.0, 0.0)


def load_node_config(
    path: str | Path, vehicle_id: str = DEFAULT_VEHICLE, mode: str | None = None
) -> NodeConfig:
    """A :class:`NodeConfig` from an experiment file (docs/experiments.md).

    Reads ``vehicle``, ``[controller]``, ``[trajectory]``, ``[plant] control_period``,
    and the encoder model of ``[motor_driver]`` (``counts_per_rev``,
    ``encoder_noise_std``) to match the estimator's angle noise as
    ``sim.experiment`` does. ``mode`` defaults to the file's first mode.

    Raises:
        ConfigError: naming the file, the key and the value.
    """
    root = read_toml(path)
    vehicle = vehicle_of_experiment(root)
    trajectory = trajectory_from_table(root.table("trajectory")) if "trajectory" in root else None
    settings = controller_settings_from_table(root.table("controller", required=False))
    driver = root.table("motor_driver", required=False)
    settings = match_encoder_noise(
        settings,
        driver.integer("counts_per_rev", vehicle.counts_per_rev, low=1),
        driver.nonnegative("encoder_noise_std", 0.0),
        vehicle,
    )
    modes = root.raw("modes", list(CONTROLLER_MODES))
    if mode is None:
        if not isinstance(modes, list) or not modes or modes[0] not in CONTROLLER_MODES:
            raise root.error("modes", f"must be a list of {', '.join(CONTROLLER_MODES)}", modes)
        mode = modes[0]
    if mode not in CONTROLLER_MODES:
        raise UnknownModeError(
            f"--mode: unknown mode {shown(mode)}; choose one of {', '.join(CONTROLLER_MODES)}"
        )
    mode = ControllerMode(mode)
    period = root.table("plant", required=False).positive("control_period", DEFAULT_CONTROL_PERIOD)
    vehicle_keys(vehicle_id)  # checks the id
    start = tuple(trajectory.start_pose) if trajectory is not None else (0.0, 0.0, 0.0)
    return NodeConfig(vehicle_id, vehicle, settings, mode, period, trajectory, start)
