"""Controller settings from a config file's ``[controller]`` table.

::

    [controller]
    kp = [4.0, 4.0, 4.0]          # K_P per axis (x, y, psi) [1/s^2]
    kd = [4.0, 4.0, 4.0]          # K_D [1/s]
    solver = "daqp"               # QP backend of the qp mode
    backend = "numpy"             # controller backend: "numpy" (reference) or "compiled" (C++)
    friction_compensation = true  # joint feedforward M_f(qdot) added to the torques

    [controller.estimator]        # EstimatorConfig fields
    consensus_factor = 3.0

    [controller.allocator]        # AllocatorConfig fields (weights below)
    null_space_gain = [1.0, 0.1]
    time_budget = 0.0005          # [s]; omit for none

    [controller.qp]               # QpWeights fields
    tracking = 100.0
    friction_faces = 8

    [controller.friction]         # FrictionConfig fields (allocator/estimation/friction.py)
    use_in_qp = true              # the qp mode's pyramids on the estimated mu_i (1 - margin)
    margin = 0.0

The same gains and settings serve every mode of a comparison.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

from allocator.allocation import AllocatorConfig, QpWeights, available_backends, make_backend
from allocator.config import Table
from allocator.control.backend import CONTROLLER_BACKENDS, DEFAULT_BACKEND
from allocator.control.reference import Gains
from allocator.errors import InputError, PcvError
from allocator.estimation.estimator import EstimatorConfig
from allocator.estimation.friction import FrictionConfig
from allocator.model.vehicle import Vehicle


@dataclass(frozen=True)
class ControllerSettings:
    """Everything a :class:`~allocator.control.controller.Controller` takes besides the mode."""

    gains: Gains = field(default_factory=Gains)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    allocator: AllocatorConfig = field(default_factory=AllocatorConfig)
    solver: str = "daqp"
    friction_compensation: bool = True
    backend: str = DEFAULT_BACKEND
    friction: FrictionConfig = field(default_factory=FrictionConfig)


def _fields_from_table(
    table: Table, cls: type[Any], exclude: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Keyword arguments for dataclass ``cls`` from ``table``; errors name the key."""
    names = {f.name for f in dataclasses.fields(cls)} - set(exclude)
    table.reject_unknown(names)
    values: dict[str, Any] = {}
    for name, value in table.data.items():
        if isinstance(value, list):
            value = tuple(value)
        values[name] = value
    return values


_Config = TypeVar("_Config")


def _build(
    table: Table, cls: type[_Config], exclude: tuple[str, ...] = (), **extra: Any
) -> _Config:
    values = _fields_from_table(table, cls, exclude)
    try:
        return cls(**values, **extra)
    except (PcvError, ValueError, TypeError) as exc:
        # the dataclass names the field in its message: map it to the dotted key
        name = getattr(exc, "argument", None) or next(
            (n for n in values if n in str(exc)), "<table>"
        )
        raise table.error(name, str(exc), values.get(name)) from None


def controller_settings_from_table(table: Table) -> ControllerSettings:
    """Parse a ``[controller]`` table (every key optional)."""
    table.reject_unknown(
        {
            "kp",
            "kd",
            "solver",
            "friction_compensation",
            "estimator",
            "allocator",
            "qp",
            "backend",
            "friction",
        }
    )
    try:
        gains = Gains(**{k: tuple(table.numbers(k, 3)) for k in ("kp", "kd") if k in table})
    except InputError as exc:  # e.g. a negative gain: name the key, as for every other value
        message = str(exc).removeprefix(f"{exc.argument}: ").split(". Got: ")[0]  # value once
        raise table.error(exc.argument, message, table.data.get(exc.argument)) from None
    solver = table.string("solver", "daqp")
    if solver not in available_backends():
        raise table.error(
            "solver", f"unknown QP backend; available: {', '.join(available_backends())}", solver
        )
    weights = _build(table.table("qp", required=False), QpWeights)
    allocator = _build(
        table.table("allocator", required=False),
        AllocatorConfig,
        exclude=("weights",),
        weights=weights,
    )
    try:  # the backend checks its settings' names now, not at the first solve
        make_backend(solver, **allocator.solver_settings)
    except InputError as exc:
        raise table.table("allocator", required=False).error(
            "solver_settings", str(exc).removeprefix("solver_settings: "), allocator.solver_settings
        ) from None
    estimator = _build(table.table("estimator", required=False), EstimatorConfig)
    friction = _build(table.table("friction", required=False), FrictionConfig)
    return ControllerSettings(
        gains,
        estimator,
        allocator,
        solver,
        table.boolean("friction_compensation", True),
        table.string("backend", DEFAULT_BACKEND, choices=CONTROLLER_BACKENDS),
        friction,
    )


def match_encoder_noise(
    settings: ControllerSettings, counts_per_rev: int, angle_noise_std: float, vehicle: Vehicle
) -> ControllerSettings:
    """Give the estimator the encoder model of the vehicle it runs on (counts per
    revolution [-] and the std of the noise on each angle reading [rad]), unless the
    settings set the estimator's angle noise themselves."""
    estimator = settings.estimator
    if estimator.roll_angle_noise is not None or estimator.steer_angle_noise is not None:
        return settings
    if counts_per_rev == vehicle.counts_per_rev and angle_noise_std == 0.0:
        return settings  # the estimator's default is this quantization already
    angle = math.sqrt((2 * math.pi / counts_per_rev) ** 2 / 12 + angle_noise_std**2)
    estimator = dataclasses.replace(estimator, roll_angle_noise=angle, steer_angle_noise=angle)
    return dataclasses.replace(settings, estimator=estimator)
