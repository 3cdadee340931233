"""Motor-driver emulation: what happens between a torque command and a joint.

The chain, applied to each of the 8 joints (joint order ``[roll_1, steer_1, ...,
roll_4, steer_4]``, torques in N m, rates in rad/s), in order:

1. **watchdog**: if no command arrived for longer than ``watchdog_timeout`` [s],
   the torque reference is zero (until the next command);
2. **saturation**: the command is clipped to the vehicle's ``torque_max``;
3. **current loop**: the delivered motor torque follows the reference with a
   first-order lag of time constant ``current_time_constant`` [s]
   (exact discretization ``tau += (1 - exp(-dt / T)) (ref - tau)``);
4. **back-EMF**: the torque the motor can deliver in the direction of motion
   falls linearly with speed, from ``torque_max`` at rest to 0 at the no-load
   speed w0 (``roll_no_load_speed`` / ``steer_no_load_speed`` [rad/s]); against
   the motion (braking) the full ``torque_max`` is available:

   .. math::

       -\\tau_{max} \\operatorname{sat}_{[0,1]}(1 + \\dot q / w_0) \\le \\tau
       \\le \\tau_{max} \\operatorname{sat}_{[0,1]}(1 - \\dot q / w_0)

   so a wheel with no load (slipping on ice) cannot spin faster than w0. The
   lag state is clamped too (the current cannot exceed what the voltage allows);
5. **drive-train friction**: the joint receives ``tau - M_f(qdot)`` with
   ``M_f`` = :meth:`allocator.model.vehicle.Vehicle.friction_torque`, the same model
   the controller compensates (``friction = false`` turns it off).

The encoder side (quantization, noise) is :mod:`pcv_sim.encoder`; its parameters
live in the same ``[motor_driver]`` table because the driver board reads the
encoders. No DART: usable and testable without it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from allocator.config import Table
from allocator.model.kinematics import N_JOINTS, ROLL, STEER
from allocator.model.vehicle import Vehicle
from allocator.validation import as_flag, as_integer, as_number, as_vector
from pcv_sim.checks import as_table, build_from_table


def _flag_arrays() -> tuple[np.ndarray, ...]:
    """The 2^8 read-only (8,) bool arrays, indexed by bit mask (bit j: joint j)."""
    arrays = []
    for mask in range(1 << N_JOINTS):
        array = np.array([bool(mask >> j & 1) for j in range(N_JOINTS)])
        array.flags.writeable = False
        arrays.append(array)
    return tuple(arrays)


_FLAGS = _flag_arrays()  # flags are kept as bit masks per step, turned into arrays per period
_ALL_FALSE, _ALL_TRUE = _FLAGS[0], _FLAGS[-1]
_BITS = tuple(1 << j for j in range(N_JOINTS))


@dataclass(frozen=True)
class MotorDriverConfig:
    """Parameters of the motor drivers and encoders (TOML table ``[motor_driver]``).

    Attributes:
        current_time_constant: current-loop lag T [s], >= 0 (0: no lag).
        roll_no_load_speed: rolling motors' no-load speed w0 [rad/s], > 0
            (``inf``: no back-EMF limit).
        steer_no_load_speed: steering motors' no-load speed w0 [rad/s], > 0.
        friction: apply the vehicle's drive-train friction to the joints.
        watchdog_timeout: command silence [s] after which torque is zeroed, > 0
            (``inf``: never).
        counts_per_rev: encoder counts per joint revolution, >= 1 (None: the
            vehicle's ``counts_per_rev``).
        encoder_noise_std: standard deviation of the Gaussian noise added to each
            joint angle before quantization [rad], >= 0.
    """

    current_time_constant: float = 1e-3
    roll_no_load_speed: float = 50.0
    steer_no_load_speed: float = 50.0
    friction: bool = True
    watchdog_timeout: float = 0.05
    counts_per_rev: int | None = None
    encoder_noise_std: float = 0.0

    def __post_init__(self) -> None:
        checked = {
            "current_time_constant": as_number(
                "current_time_constant", self.current_time_constant, low=0.0
            ),
            "roll_no_load_speed": as_number(
                "roll_no_load_speed",
                self.roll_no_load_speed,
                low=0.0,
                strict_low=True,
                allow_inf=True,
            ),
            "steer_no_load_speed": as_number(
                "steer_no_load_speed",
                self.steer_no_load_speed,
                low=0.0,
                strict_low=True,
                allow_inf=True,
            ),
            "friction": as_flag("friction", self.friction),
            "watchdog_timeout": as_number(
                "watchdog_timeout", self.watchdog_timeout, low=0.0, strict_low=True, allow_inf=True
            ),
            "counts_per_rev": (
                None
                if self.counts_per_rev is None
                else as_integer("counts_per_rev", self.counts_per_rev, low=1)
            ),
            "encoder_noise_std": as_number("encoder_noise_std", self.encoder_noise_std, low=0.0),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @classmethod
    def from_dict(cls, data: Mapping | Table, prefix: str = "motor_driver.") -> MotorDriverConfig:
        """Build from a parsed ``[motor_driver]`` table (missing keys take the defaults).

        Raises:
            ConfigError: unknown key or bad value, naming the dotted key.
        """
        return build_from_table(as_table(data, prefix), cls)


@dataclass(frozen=True)
class DriverFlags:
    """Per-joint driver status over one control period, each (8,) bool in joint order.

    Attributes:
        saturated: the command exceeded ``torque_max`` and was clipped.
        back_emf_limited: the speed-dependent limit cut the delivered torque.
        watchdog_tripped: torque was zeroed because commands stopped arriving.
    """

    saturated: np.ndarray
    back_emf_limited: np.ndarray
    watchdog_tripped: np.ndarray

    @property
    def any(self) -> bool:
        """True if any flag of any joint is set."""
        return bool(
            self.saturated.any() or self.back_emf_limited.any() or self.watchdog_tripped.any()
        )


class MotorDriver:
    """The eight motor drivers of a vehicle (torque chain of this module's docstring).

    Usage: :meth:`reset`, then per control period :meth:`command` (when a command
    arrives) and, per physics step, :meth:`step` to get the joint torques;
    :meth:`take_flags` once per control period.

    The per-step work is done on Python floats (a numpy operation on 8 values
    costs more than the arithmetic); the vehicle's limits and friction
    coefficients are read once, here.

    Args:
        vehicle: gives ``torque_max`` and ``friction_torque``.
        config: driver parameters.
    """

    def __init__(self, vehicle: Vehicle, config: MotorDriverConfig | None = None):
        self.config = config or MotorDriverConfig()
        self.torque_max = np.array(vehicle.torque_max, dtype=float)  # (8,) [N m]
        no_load = np.empty(N_JOINTS)
        no_load[ROLL] = self.config.roll_no_load_speed
        no_load[STEER] = self.config.steer_no_load_speed
        self.no_load_speed = no_load  # (8,) [rad/s]
        # per-joint constants as Python floats, in joint order
        self._torque_max = self.torque_max.tolist()
        self._neg_torque_max = (-self.torque_max).tolist()
        self._slope = (self.torque_max / no_load).tolist()  # [N m s/rad], 0 where w0 = inf
        self._friction = _Friction.of(vehicle) if self.config.friction else None
        self._dt = math.nan
        self._alpha = 1.0
        self.reset()

    def reset(self, stamp: float = 0.0) -> None:
        """Zero the delivered torques and the command; arm the watchdog at ``stamp`` [s]."""
        self._command = [0.0] * N_JOINTS  # saturated reference [N m]
        self._torque = [0.0] * N_JOINTS  # delivered motor torque [N m]
        self._last_command_stamp = float(stamp)
        self._saturated = 0  # bit masks, bit j for joint j
        self._limited = 0
        self._tripped = False

    def command(self, torque: ArrayLike, stamp: float) -> None:
        """Receive a torque command.

        Args:
            torque: (8,) commanded motor torques [N m], finite.
            stamp: arrival time [s] (resets the watchdog).

        Raises:
            InputError: wrong shape or non-finite entries.
        """
        values = as_vector("torque", torque, N_JOINTS).tolist()
        command, saturated = [], 0
        limits = zip(values, self._torque_max, self._neg_torque_max, _BITS, strict=True)
        for value, high, low, bit in limits:
            if value > high:
                value, saturated = high, saturated | bit
            elif value < low:
                value, saturated = low, saturated | bit
            command.append(value)
        self._command, self._saturated = command, saturated
        self._last_command_stamp = float(stamp)

    def step(self, joint_rate: np.ndarray, stamp: float, dt: float) -> np.ndarray:
        """Advance the drivers by one physics step and return the joint torques.

        Args:
            joint_rate: (8,) true joint rates [rad/s] at the start of the step
                (unchecked: hot path).
            stamp: time at the start of the step [s].
            dt: step length [s], > 0.

        Returns:
            (8,) torque applied to each joint [N m]: motor torque minus friction.
        """
        return np.array(self.step_values(np.asarray(joint_rate, dtype=float).tolist(), stamp, dt))

    def step_values(self, joint_rate: list[float], stamp: float, dt: float) -> list[float]:
        """:meth:`step` on Python floats: ``joint_rate`` and the result are lists of 8
        (the plant's hot path)."""
        if dt != self._dt:
            tc = self.config.current_time_constant
            self._dt, self._alpha = dt, 1.0 if tc == 0.0 else -math.expm1(-dt / tc)
        tripped = stamp - self._last_command_stamp > self.config.watchdog_timeout
        self._tripped |= tripped
        reference = _ZERO if tripped else self._command
        alpha = self._alpha
        # x - 0.0 is x for every float, so no friction is a list of zeros
        friction = _ZERO if self._friction is None else self._friction(joint_rate)
        delivered, applied, limited_mask = [], [], self._limited
        for tau, ref, rate, slope, high, low, bit, loss in zip(
            self._torque,
            reference,
            joint_rate,
            self._slope,
            self._torque_max,
            self._neg_torque_max,
            _BITS,
            friction,
            strict=False,
        ):
            torque = tau + alpha * (ref - tau)  # within +-tau_max
            drop = slope * rate  # tau_max qdot / w0 [N m]
            # the envelope of the module docstring; its +-tau_max caps are implied by |torque|
            # (comparisons written so that NaN propagates as through np.minimum / np.maximum)
            high -= drop
            if high < 0.0:
                high = 0.0
            low -= drop
            if low > 0.0:
                low = 0.0
            limited = high if torque > high or high != high else torque
            if limited < low or low != low:
                limited = low
            if limited != torque:
                limited_mask |= bit
            delivered.append(limited)
            applied.append(limited - loss)
        self._limited = limited_mask
        self._torque = delivered
        return applied

    @property
    def motor_torque(self) -> np.ndarray:
        """(8,) torque the motors deliver now, before friction [N m] (a copy)."""
        return np.array(self._torque)

    def take_flags(self) -> DriverFlags:
        """The flags since the last call, then clear them (call once per control period).

        The returned arrays are read-only and may be shared between frames.
        """
        flags = driver_flags(self._saturated, self._limited, self._tripped)
        self._limited = 0
        self._tripped = False
        return flags


def driver_flags(saturated: int, limited: int, tripped: bool) -> DriverFlags:
    """The (shared, read-only) flags of the bit masks ``saturated`` and ``limited`` (bit j:
    joint j) and of ``tripped`` (every joint)."""
    key = (saturated, limited, tripped)
    flags = _FLAG_SETS.get(key)
    if flags is None:  # immutable, so one instance per combination serves every period
        flags = DriverFlags(
            _FLAGS[saturated], _FLAGS[limited], _ALL_TRUE if tripped else _ALL_FALSE
        )
        if len(_FLAG_SETS) < 4096:  # a few combinations occur; bound the rest
            _FLAG_SETS[key] = flags
    return flags


_ZERO = [0.0] * N_JOINTS
_FLAG_SETS: dict[tuple[int, int, bool], DriverFlags] = {}


class _Friction:
    """``vehicle.friction_torque`` with its coefficients read once.

    ``M_f = viscous qdot + coulomb tanh(qdot / coulomb_smoothing)``, evaluated
    with the same operations (numpy's tanh: ``math.tanh`` differs in the last bit).
    """

    def __init__(self, vehicle: Vehicle):
        viscous, coulomb = np.empty(N_JOINTS), np.empty(N_JOINTS)
        viscous[ROLL], viscous[STEER] = vehicle.roll_viscous, vehicle.steer_viscous
        coulomb[ROLL], coulomb[STEER] = vehicle.roll_coulomb, vehicle.steer_coulomb
        self._viscous, self._coulomb = viscous.tolist(), coulomb.tolist()
        self._smoothing = float(vehicle.coulomb_smoothing)

    @classmethod
    def of(cls, vehicle: Vehicle) -> Callable[[list[float]], list[float]]:
        """The cached model if it reproduces ``vehicle.friction_torque`` bit for bit on
        probe rates, else ``vehicle.friction_torque`` itself (a changed friction model
        must still be the one the controller compensates)."""
        try:
            model = cls(vehicle)
        except (AttributeError, TypeError, ValueError):
            model = None
        rng = np.random.default_rng(0)
        probes = [
            np.array([0.0, -0.0, 1e-4, -0.03, 0.05, -1.0, 37.5, -400.0]),
            rng.normal(0.0, 0.1, N_JOINTS),
            rng.normal(0.0, 20.0, N_JOINTS),
        ]
        for rates in probes:
            expected = np.asarray(vehicle.friction_torque(rates), dtype=float)
            if (
                model is None
                or expected.shape != (N_JOINTS,)
                or np.array(model(rates.tolist())).tobytes() != expected.tobytes()
            ):
                return lambda rates: np.asarray(
                    vehicle.friction_torque(np.array(rates)), dtype=float
                ).tolist()
        assert model is not None  # else the first probe returned above
        return model

    def __call__(self, rates: list[float]) -> list[float]:
        """Friction torques [N m] of the 8 joint rates [rad/s]."""
        smoothing = self._smoothing
        tanh = np.tanh([rate / smoothing for rate in rates]).tolist()
        return [
            v * rate + c * t
            for v, rate, c, t in zip(self._viscous, rates, self._coulomb, tanh, strict=True)
        ]
