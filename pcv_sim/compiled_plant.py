"""The plant's ``compiled`` backend: motor drivers, encoders and truth on ``pcv_sim._plant`` (C++).

The Python classes are the reference (:class:`~pcv_sim.motor_driver.MotorDriver`,
:class:`~pcv_sim.encoder.Encoder`, ``DartPlant._geometry`` and ``DartPlant.truth``); the
kernels evaluate the same scalar formulas in the same order, so every output is
bit-identical to theirs (tests/sim/test_compiled_plant.py), not merely equal to
round-off. Two results the C library would compute differently are Python's own,
called back by the kernels: numpy's ``tanh`` (drive-train friction) and
``math.hypot`` (the caster heading's norm). What stays in Python: the input checks,
the encoder noise draws (the same generator), the terrain models and the DART calls.

:class:`CompiledMotorDriver` and :class:`CompiledEncoder` keep their reference's
interface (the plant's ``driver`` and ``encoder`` attributes), plus the plant's hot
paths on DART's dof order (:meth:`CompiledMotorDriver.map_dofs`,
:meth:`CompiledEncoder.sample_dofs`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

import pcv_sim._plant as _plant
from allocator.model.kinematics import N_JOINTS
from allocator.model.vehicle import Vehicle
from allocator.validation import as_vector
from pcv_sim.encoder import Encoder
from pcv_sim.motor_driver import (
    DriverFlags,
    MotorDriver,
    MotorDriverConfig,
    _Friction,
    driver_flags,
)

_FLOAT64 = np.dtype(np.float64)

#: Size of the truth kernel's output: the :class:`~pcv_sim.plant.PlantTruth` fields in order.
TRUTH_SIZE = 42

#: The divergence test of the plant's state: sum(q_k^2) finite, summed in order.
finite_state: Callable[[NDArray[np.float64]], bool] = _plant.finite_state


class CompiledMotorDriver(MotorDriver):
    """:class:`~pcv_sim.motor_driver.MotorDriver` on the ``pcv_sim._plant.Drivers`` kernel.

    The drive-train friction is the cached model's coefficients with numpy's tanh, or
    (a vehicle whose ``friction_torque`` differs from the cached model) that method,
    called back per step.
    """

    def __init__(self, vehicle: Vehicle, config: MotorDriverConfig | None = None):
        super().__init__(vehicle, config)
        friction: object = None
        if isinstance(self._friction, _Friction):
            model = self._friction
            friction = (model._viscous, model._coulomb, model._smoothing)
        elif self._friction is not None:

            def friction(rates: NDArray[np.float64]) -> NDArray[np.float64]:
                return np.asarray(vehicle.friction_torque(rates), dtype=float)

        self._kernel = _plant.Drivers(
            self._torque_max,
            self._slope,
            float(self.config.watchdog_timeout),
            friction,
            np.tanh,
        )
        self._kernel.reset(self._last_command_stamp)

    def reset(self, stamp: float = 0.0) -> None:
        super().reset(stamp)
        kernel = getattr(self, "_kernel", None)  # None while MotorDriver.__init__ runs
        if kernel is not None:
            kernel.reset(float(stamp))

    def command(self, torque: ArrayLike, stamp: float) -> None:
        # the kernel checks a float64 array itself (shape, finite); anything else, or a
        # refused array, goes through the reference's conversion and errors
        if (
            type(torque) is np.ndarray
            and torque.dtype == _FLOAT64
            and self._kernel.command(torque, stamp)
        ):
            return
        if not self._kernel.command(as_vector("torque", torque, N_JOINTS), stamp):
            raise AssertionError("as_vector returned a vector the kernel refused")

    def _set_dt(self, dt: float) -> None:
        if dt != self._dt:
            tc = self.config.current_time_constant
            self._dt, self._alpha = dt, 1.0 if tc == 0.0 else -math.expm1(-dt / tc)
            self._kernel.set_alpha(self._alpha)

    def step_values(self, joint_rate: list[float], stamp: float, dt: float) -> list[float]:
        self._set_dt(dt)
        applied: list[float] = self._kernel.step(np.asarray(joint_rate, dtype=float), stamp)
        return applied

    def map_dofs(
        self, dofs: Sequence[int], n_dofs: int, dt: float
    ) -> Callable[[NDArray[np.float64], float, NDArray[np.float64]], None]:
        """The plant's per-step call for physics steps of ``dt`` [s]:
        ``drive(qdot, stamp, forces)`` reads the joint rates from the skeleton's
        velocities ``qdot`` (n_dofs,) at ``dofs`` (the DART dof of each joint) and writes
        the applied torques there into ``forces`` (n_dofs,), zero elsewhere."""
        self._set_dt(dt)
        self._kernel.map_dofs([int(dof) for dof in dofs], int(n_dofs))
        drive: Callable[[NDArray[np.float64], float, NDArray[np.float64]], None] = (
            self._kernel.step_dofs
        )
        return drive

    @property
    def motor_torque(self) -> np.ndarray:
        return np.array(self._kernel.motor_torque())

    def take_flags(self) -> DriverFlags:
        return driver_flags(*self._kernel.take_masks())


class CompiledEncoder(Encoder):
    """:class:`~pcv_sim.encoder.Encoder` on the ``pcv_sim._plant.Encoders`` kernel (the noise is
    drawn in Python, from the same generator in the same order)."""

    def reset(self, positions: np.ndarray, seed: int = 0) -> np.ndarray:
        angles = super().reset(positions, seed)
        if not hasattr(self, "_kernel"):  # Encoder.__init__'s reset
            self._kernel = _plant.Encoders(self.resolution, self.rate_resolution)
        self._kernel.set_state(self._offset, self._last)
        return angles

    def _noise(self) -> NDArray[np.float64] | None:
        return self._rng.normal(0.0, self.noise_std, N_JOINTS) if self.noise_std > 0.0 else None

    def sample(
        self, positions: NDArray[np.float64] | Sequence[float]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        reading = np.empty((2, N_JOINTS))
        self._kernel.sample(np.asarray(positions, dtype=float), self._noise(), reading)
        return reading[0], reading[1]

    def map_dofs(self, dofs: Sequence[int], n_dofs: int) -> None:
        """Read the joint angles at ``dofs`` of the skeleton's positions (n_dofs,) in
        :meth:`sample_dofs`."""
        self._kernel.map_dofs([int(dof) for dof in dofs], int(n_dofs))

    def sample_dofs(
        self, q: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`sample` on the skeleton's positions (the plant's hot path)."""
        reading = np.empty((2, N_JOINTS))
        self._kernel.sample_dofs(q, self._noise(), reading)
        return reading[0], reading[1]


class CompiledTruth:
    """The plant's contact geometry and ground truth on the ``pcv_sim._plant.Vehicle`` kernel.

    Args:
        caster_axes: per caster, the wheel axle below the steering axis (x, y, z) in L [m].
        caster_offset: b [m].
        wheel_radius: r [m].
        dofs: the DART dof of each joint, joint order.
        n_dofs: the skeleton's number of dofs.
    """

    def __init__(
        self,
        caster_axes: Sequence[tuple[float, float, float]],
        caster_offset: float,
        wheel_radius: float,
        dofs: Sequence[int],
        n_dofs: int,
    ):
        self._kernel = _plant.Vehicle(
            [tuple(axis) for axis in caster_axes],
            float(caster_offset),
            float(wheel_radius),
            [int(dof) for dof in dofs],
            int(n_dofs),
            math.hypot,
        )
        #: contact_points(q) -> the four wheel centres [(x, y)] in W [m] (DartPlant._geometry's)
        self.contact_points: Callable[[NDArray[np.float64]], list[tuple[float, float]]] = (
            self._kernel.contact_points
        )
        #: values(q, qdot, chassis, wheel_1, .., wheel_4, mu, out): DartPlant.truth's
        #: values (TRUTH_SIZE,) into out; chassis and wheels: [w; v] (6,) in W
        self.values: Callable[..., None] = self._kernel.truth
