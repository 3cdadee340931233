"""The plant interface: what a simulated (or real) vehicle offers the loop.

A :class:`Plant` has the shape of an upkie backend: :meth:`~Plant.reset`,
:meth:`~Plant.step`, :meth:`~Plant.observe`, :meth:`~Plant.close`, plus
:meth:`~Plant.truth` for the evaluator only (a real vehicle has none). The
controller sees :class:`EncoderFrame` values and nothing else.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from allocator.config import Table
from allocator.errors import InputError
from allocator.validation import as_number, as_numbers
from pcv_sim.checks import as_table, build_from_table
from pcv_sim.motor_driver import DriverFlags

#: How a :class:`~pcv_sim.dart_plant.DartPlant` computes the work around DART's step:
#: ``python`` (the readable reference: pcv_sim/motor_driver.py, pcv_sim/encoder.py and the
#: plant's own geometry and truth) or ``compiled`` (the same formulas in C++,
#: :mod:`pcv_sim.compiled_plant`, bit-identical outputs).
PYTHON, COMPILED = "python", "compiled"
PLANT_BACKENDS = (PYTHON, COMPILED)
DEFAULT_PLANT_BACKEND = COMPILED


def checked_plant_backend(backend: object) -> str:
    """``backend`` if it is one of :data:`PLANT_BACKENDS`.

    Raises:
        InputError: naming ``backend`` and the choices.
    """
    if not isinstance(backend, str) or backend not in PLANT_BACKENDS:
        raise InputError(
            "backend",
            f"unknown plant backend {backend!r}; choose one of {', '.join(PLANT_BACKENDS)}",
        )
    return backend


@dataclass(frozen=True)
class EncoderFrame:
    """One control period's encoder readings, as the controller receives them.

    Attributes:
        seq: frame number, 0 for the frame returned by ``reset``, then +1 per step.
        stamp: simulation time at the end of the period [s] (0 at reset).
        positions: (8,) joint angles from quantized counts [rad], joint order;
            rolling joints relative to reset, steering joints absolute (phi_i).
        rates: (8,) joint rates from count differences over the period [rad/s].
        flags: per-joint driver status over the period.
    """

    seq: int
    stamp: float
    positions: np.ndarray
    rates: np.ndarray
    flags: DriverFlags


@dataclass(frozen=True)
class PlantTruth:
    """Ground truth, for evaluation only (never fed to the controller).

    Attributes:
        stamp: simulation time [s].
        pose: (3,) (x [m], y [m], psi [rad]) of the body frame L in the world W.
        twist: (3,) body twist (vx [m/s], vy [m/s], wz [rad/s]) in L.
        contact_slip: (4, 2) material velocity of each wheel at its contact point
            [m/s], (longitudinal, lateral) in the caster's heading frame; zero
            when the wheel rolls without slipping.
        mu: (4,) friction coefficient in effect at each wheel [-].
        contact_points: (4, 2) contact points (x, y) of the wheels in W [m].
        joint_positions: (8,) true joint angles [rad] (DART's, not quantized).
        joint_rates: (8,) true joint rates [rad/s].
    """

    stamp: float
    pose: np.ndarray
    twist: np.ndarray
    contact_slip: np.ndarray
    mu: np.ndarray
    contact_points: np.ndarray
    joint_positions: np.ndarray
    joint_rates: np.ndarray


@dataclass(frozen=True)
class PlantConfig:
    """Simulation parameters (TOML table ``[plant]``).

    Attributes:
        physics_dt: physics step [s], > 0 (DART contact is good up to 2 ms).
        control_period: period of ``step`` and of the encoder frames [s], a whole
            number of physics steps.
        settle_time: time simulated with zero torques after spawning, before
            t = 0 [s], >= 0.
        initial_pose: (x [m], y [m], psi [rad]) of the body frame in the world.
        initial_steer: (4,) steering angles phi_i [rad] relative to the body.
        spawn_clearance: gap between wheels and ground at spawn [m], >= 0.
        ground_mu: friction coefficient of the ground [-] (terrain values above
            it have no effect).
        ground_size: side of the square ground box [m].
        creep_compliance: tyre creep c [(m/s)/N], >= 0: each wheel's contact slips at
            -c times the tangential force it transmits (longitudinal and lateral
            alike, within the friction bound; :mod:`pcv_sim.creep`). 0 (the default): rigid
            contact, no creep.
    """

    physics_dt: float = 1e-3
    control_period: float = 1e-3
    settle_time: float = 0.4
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_steer: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    spawn_clearance: float = 0.002
    ground_mu: float = 1.0
    ground_size: float = 200.0
    creep_compliance: float = 0.0

    def __post_init__(self) -> None:
        positive: dict[str, Any] = {"low": 0.0, "strict_low": True}
        checked = {
            "physics_dt": as_number("physics_dt", self.physics_dt, **positive),
            "control_period": as_number("control_period", self.control_period, **positive),
            "settle_time": as_number("settle_time", self.settle_time, low=0.0),
            "initial_pose": as_numbers("initial_pose", self.initial_pose, 3),
            "initial_steer": as_numbers("initial_steer", self.initial_steer, 4),
            "spawn_clearance": as_number("spawn_clearance", self.spawn_clearance, low=0.0),
            "ground_mu": as_number("ground_mu", self.ground_mu, low=0.0),
            "ground_size": as_number("ground_size", self.ground_size, **positive),
            "creep_compliance": as_number("creep_compliance", self.creep_compliance, low=0.0),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)
        ratio = self.control_period / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise InputError(
                "control_period",
                "must be a whole number of physics steps "
                f"(physics_dt = {self.physics_dt}). Got: {self.control_period!r}",
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.physics_dt)

    @property
    def settle_steps(self) -> int:
        """Physics steps of settling (``settle_time`` rounded to whole steps)."""
        return round(self.settle_time / self.physics_dt)

    @classmethod
    def from_dict(cls, data: Mapping | Table, prefix: str = "plant.") -> PlantConfig:
        """Build from a parsed ``[plant]`` table (missing keys take the defaults).

        Raises:
            ConfigError: unknown key or bad value, naming the dotted key.
        """
        return build_from_table(as_table(data, prefix), cls)


class Plant(ABC):
    """A vehicle the loop can drive: reset, then step with torques and observe.

    Usable as a context manager (``close`` on exit).
    """

    @abstractmethod
    def reset(self, seed: int = 0) -> EncoderFrame:
        """Start a new run (deterministic for a given seed); return frame 0 at t = 0."""

    @abstractmethod
    def step(self, torque_cmd: np.ndarray | None) -> EncoderFrame:
        """Apply ``torque_cmd`` (8,) [N m] for one control period and return the new frame.

        ``None`` means no command arrived this period: the drivers hold the last
        one until their watchdog trips.
        """

    @abstractmethod
    def observe(self) -> EncoderFrame:
        """The latest encoder frame (the one the last ``reset``/``step`` returned)."""

    @abstractmethod
    def truth(self) -> PlantTruth:
        """Ground truth now (evaluation only)."""

    def close(self) -> None:  # noqa: B027 (optional: a plant without resources has nothing to do)
        """Release the simulation's resources."""

    def __enter__(self) -> Plant:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
