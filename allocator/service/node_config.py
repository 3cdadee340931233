"""What the allocator node runs (:class:`NodeConfig`), read from an experiment file."""

from __future__ import annotations

import math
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
from allocator.wire.values import MAX_STATES

DEFAULT_VEHICLE = "pcv-1"
DEFAULT_CONTROL_PERIOD = 1e-3  # [s], the plant's default ``[plant] control_period``
#: [m] default ``[service] max_start_distance``: farthest a replacing trajectory may
#: start from the pose estimate (the vehicle's own length scale: a step the law takes
#: in about a second at the default gains, within the commanded-speed bound)
DEFAULT_MAX_START_DISTANCE = 2.0
#: [deg] default ``[service] max_start_heading_deg``: the same for the heading
DEFAULT_MAX_START_HEADING_DEG = 45.0
#: [m] and [deg]: the largest values the two keys take (a bound is a bound)
MAX_START_DISTANCE, MAX_START_HEADING_DEG = 100.0, 180.0
#: default ``[service] state_batch``: answered frames per ``AllocatorStates`` message on
#: ``pcv/<vehicle>/state`` (1 .. ``wire.MAX_STATES``; 1: one message per frame). At 1 kHz a
#: state waits at most 10 ms; a third message per period on the two nodes' CPUs cost the
#: lockstep step ~40 us (docs/performance.md, "The state stream in batches")
DEFAULT_STATE_BATCH = 10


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
        max_start_distance: [m] a replacing trajectory whose start is farther than
            this from the pose estimate is rejected (``[service]``, issue 14).
        max_start_heading: [rad] the same for its start heading.
        state_batch: answered frames per ``AllocatorStates`` message (``[service]``;
            :class:`~allocator.service.node.AllocatorNode`: when a partial one is sent).
    """

    vehicle_id: str
    vehicle: Vehicle
    settings: ControllerSettings
    mode: ControllerMode = ControllerMode.QP
    period: float = DEFAULT_CONTROL_PERIOD
    trajectory: Trajectory | None = None
    start_pose: tuple = (0.0, 0.0, 0.0)
    max_start_distance: float = DEFAULT_MAX_START_DISTANCE
    max_start_heading: float = math.radians(DEFAULT_MAX_START_HEADING_DEG)
    state_batch: int = DEFAULT_STATE_BATCH


def load_node_config(
    path: str | Path, vehicle_id: str = DEFAULT_VEHICLE, mode: str | None = None
) -> NodeConfig:
    """A :class:`NodeConfig` from an experiment file (docs/experiments.md).

    Reads ``vehicle``, ``[controller]``, ``[trajectory]``, ``[plant] control_period``,
    the encoder model of ``[motor_driver]`` (``counts_per_rev``,
    ``encoder_noise_std``) to match the estimator's angle noise as
    ``pcv_sim.experiment`` does, and ``[service]``: ``max_start_distance`` [m] in
    (0, :data:`MAX_START_DISTANCE`] and ``max_start_heading_deg`` in (0,
    :data:`MAX_START_HEADING_DEG`], ``state_batch`` in [1, ``wire.MAX_STATES``]. ``mode``
    defaults to the file's first mode.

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
    service = root.table("service", required=False)
    service.reject_unknown({"max_start_distance", "max_start_heading_deg", "state_batch"})
    distance = service.number(
        "max_start_distance",
        DEFAULT_MAX_START_DISTANCE,
        low=0.0,
        strict_low=True,
        high=MAX_START_DISTANCE,
    )
    heading = service.number(
        "max_start_heading_deg",
        DEFAULT_MAX_START_HEADING_DEG,
        low=0.0,
        strict_low=True,
        high=MAX_START_HEADING_DEG,
    )
    state_batch = service.integer("state_batch", DEFAULT_STATE_BATCH, low=1)
    if state_batch > MAX_STATES:
        raise service.error("state_batch", f"must be at most {MAX_STATES}", state_batch)
    return NodeConfig(
        vehicle_id,
        vehicle,
        settings,
        mode,
        period,
        trajectory,
        start,
        distance,
        math.radians(heading),
        state_batch,
    )
