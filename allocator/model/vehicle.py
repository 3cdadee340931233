"""The vehicle description: geometry, masses, motor limits and drive-train friction.

One file in ``configs/vehicles/`` describes a vehicle once; the controller's model
(pinocchio, :mod:`allocator.model.dynamics`) and the plant (DART, ``pcv_sim/``) both read the
URDF that :func:`allocator.model.urdf.vehicle_urdf` generates from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.config import Table, read_toml
from allocator.errors import ConfigError, InputError, shown
from allocator.model.kinematics import N_JOINTS, ROLL, STEER, CasterKinematics
from allocator.validation import as_number, as_vector

MAX_LENGTH = 100.0  #: [m] largest length of any part
MIN_LENGTH = 1e-4  #: [m] smallest (0.1 mm; below, C's 1/r and 1/b leave the floats)
MAX_MASS = 1e6  #: [kg]
MAX_TORQUE = 1e6  #: [N m] largest motor limit or drive-train friction term
MAX_MU = 10.0  #: [-] largest friction coefficient (rubber on dry concrete is ~1)
MAX_GRAVITY = 100.0  #: [m/s^2]
MAX_COUNTS_PER_REV = 2**32
_LENGTHS = (
    "platform_radius",
    "wheel_radius",
    "caster_offset",
    "caster_distance",
    "steer_axis_drop",
    "chassis_height",
    "wheel_width",
)
#: field -> (low, high), both inclusive; all finite
_FIELD_RANGES = {
    **dict.fromkeys(_LENGTHS, (MIN_LENGTH, MAX_LENGTH)),
    **dict.fromkeys(("total_mass", "wheel_mass", "steer_link_mass"), (1e-06, MAX_MASS)),
    **dict.fromkeys(("roll_torque_max", "steer_torque_max"), (1e-06, MAX_TORQUE)),
    **dict.fromkeys(
        ("roll_viscous", "roll_coulomb", "steer_viscous", "steer_coulomb"), (0.0, MAX_TORQUE)
    ),
    "coulomb_smoothing": (1e-6, 1e6),
    "mu": (1e-6, MAX_MU),
    "gravity": (1e-3, MAX_GRAVITY),
}
#: Vehicle field -> its dotted key in a vehicle file
_FIELD_KEYS = {
    **{name: f"geometry.{name}" for name in _LENGTHS[:5]},
    "chassis_height": "mass.chassis_height",
    "wheel_width": "mass.wheel_width",
    "caster_angles": "geometry.caster_angles_deg",
    "total_mass": "mass.total",
    "wheel_mass": "mass.wheel",
    "steer_link_mass": "mass.steer_link",
    **{name: f"motors.{name}" for name in ("roll_torque_max", "steer_torque_max")},
    **{
        name: f"drivetrain_friction.{name}"
        for name in (
            "roll_viscous",
            "roll_coulomb",
            "steer_viscous",
            "steer_coulomb",
            "coulomb_smoothing",
        )
    },
    "mu": "contact.mu",
    "gravity": "contact.gravity",
    "counts_per_rev": "encoders.counts_per_rev",
}


@dataclass(frozen=True)
class Inertias:
    """Rigid-body inertias derived from the masses and sizes (solid bodies).

    Moments are about each body's centre of mass, axes of its own frame [kg m^2].
    """

    chassis_mass: float  # [kg]
    chassis_moment: tuple  # (Ixx, Iyy, Izz) solid disc of radius R, height H
    wheel_moment: tuple  # (Ixx, Iyy, Izz) solid disc, spin axis y
    steer_link_moment: tuple  # (Ixx, Iyy, Izz) solid block under the steering axis


@dataclass(frozen=True)
class Vehicle:
    """A 4-powered-caster vehicle. All lengths in m, masses in kg, torques in N m.

    Use :func:`load_vehicle` to read one from a config file. Every field is checked
    (finite, within the bounds of ``_FIELD_RANGES`` above; friction terms may be 0):
    :class:`~allocator.errors.InputError` naming the field otherwise.
    """

    name: str
    platform_radius: float  # R
    wheel_radius: float  # r
    caster_offset: float  # b
    caster_distance: float  # h
    caster_angles: tuple  # beta_i [rad], caster order 1..4
    steer_axis_drop: float  # steering joint above the wheel axle
    total_mass: float  # m
    wheel_mass: float
    steer_link_mass: float
    chassis_height: float
    wheel_width: float
    roll_torque_max: float
    steer_torque_max: float
    roll_viscous: float  # [N m s/rad]
    roll_coulomb: float  # [N m]
    steer_viscous: float
    steer_coulomb: float
    coulomb_smoothing: float  # [rad/s]
    mu: float  # nominal tyre-ground friction [-]
    gravity: float  # [m/s^2]
    counts_per_rev: int  # encoder counts per joint revolution
    source: str = "<dict>"
    if TYPE_CHECKING:  # set once in __post_init__; not dataclass fields
        _kinematics: CasterKinematics = field(init=False)
        _per_joint: dict[str, NDArray[np.float64]] = field(init=False)
        _normal_load_static: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        for name, (low, high) in _FIELD_RANGES.items():
            as_number(name, getattr(self, name), low=low, high=high)
        counts = self.counts_per_rev
        if (
            isinstance(counts, bool)
            or not isinstance(counts, int | np.integer)
            or not (1 <= counts <= MAX_COUNTS_PER_REV)
        ):
            raise InputError(
                "counts_per_rev",
                f"must be an integer in [1, {MAX_COUNTS_PER_REV}]. Got: {shown(counts)}",
            )
        beta = as_vector("caster_angles", self.caster_angles, 4)
        object.__setattr__(
            self,
            "_kinematics",
            CasterKinematics(self.wheel_radius, self.caster_offset, self.caster_distance, beta),
        )
        per_joint: dict[
            str, NDArray[np.float64]
        ] = {}  # (8,) constants in joint order, computed once
        for name, roll, steer in (
            ("torque_max", self.roll_torque_max, self.steer_torque_max),
            ("viscous", self.roll_viscous, self.steer_viscous),
            ("coulomb", self.roll_coulomb, self.steer_coulomb),
        ):
            values = np.empty(N_JOINTS)
            values[ROLL], values[STEER] = roll, steer
            values.flags.writeable = False
            per_joint[name] = values
        object.__setattr__(self, "_per_joint", per_joint)
        loads = np.full(4, self.total_mass * self.gravity / 4.0)
        loads.flags.writeable = False
        object.__setattr__(self, "_normal_load_static", loads)

    # -- kinematics ---------------------------------------------------------------
    def jacobian(self, steer: ArrayLike) -> NDArray[np.float64]:
        """C(phi) of eq. (13), shape (8, 3): ``qdot = C nu`` (rows in joint order).

        Args:
            steer: (4,) steering angles phi_i [rad] relative to the body frame.
        """
        return self._kinematics.jacobian(as_vector("steer", steer, 4))

    @property
    def kinematics(self) -> CasterKinematics:
        """The unchecked fast evaluator (hot path; inputs are not validated)."""
        return self._kinematics

    # -- limits, friction, loads ------------------------------------------------------
    @property
    def torque_max(self) -> NDArray[np.float64]:
        """(8,) motor torque limits [N m] in joint order (read-only)."""
        return self._per_joint["torque_max"]

    def friction_torque(self, joint_rate: NDArray[np.float64]) -> NDArray[np.float64]:
        """Drive-train friction M_f [N m] opposing the joint rates [rad/s], shape (8,).

        ``M_f = viscous * qdot + coulomb * tanh(qdot / coulomb_smoothing)``.
        """
        table = self._per_joint
        return table["viscous"] * joint_rate + table["coulomb"] * np.tanh(
            joint_rate / self.coulomb_smoothing
        )

    @property
    def normal_load_static(self) -> NDArray[np.float64]:
        """(4,) static normal load per wheel [N]: an equal share of m g (read-only)."""
        return self._normal_load_static

    @property
    def com_height(self) -> float:
        """Height of the vehicle's centre of mass above the ground [m], as the URDF
        places the bodies (:mod:`allocator.model.urdf`): wheel centres at r, steering
        links' centres ``steer_axis_drop / 2`` above them, the chassis's ``chassis_height
        / 2`` above the steering joints."""
        r, drop = self.wheel_radius, self.steer_axis_drop
        chassis = self.total_mass - 4.0 * (self.wheel_mass + self.steer_link_mass)
        moment = (
            chassis * (r + drop + self.chassis_height / 2)
            + 4.0 * self.steer_link_mass * (r + drop / 2)
            + 4.0 * self.wheel_mass * r
        )
        return moment / self.total_mass

    @property
    def inertias(self) -> Inertias:
        m_c = self.total_mass - 4.0 * (self.wheel_mass + self.steer_link_mass)
        big_r, height = self.platform_radius, self.chassis_height
        chassis_xy = m_c * (3.0 * big_r**2 + height**2) / 12.0
        r, w = self.wheel_radius, self.wheel_width
        wheel_axle = 0.5 * self.wheel_mass * r**2
        wheel_diam = self.wheel_mass * (3.0 * r**2 + w**2) / 12.0
        # steering link: a block of b + 2 w (along heading) x 2 w (lateral) x drop (vertical)
        lx, ly, lz = self.caster_offset + 2 * w, 2 * w, self.steer_axis_drop
        mass = self.steer_link_mass
        link = (
            mass * (ly**2 + lz**2) / 12.0,
            mass * (lx**2 + lz**2) / 12.0,
            mass * (lx**2 + ly**2) / 12.0,
        )
        return Inertias(
            m_c,
            (chassis_xy, chassis_xy, 0.5 * m_c * big_r**2),
            (wheel_diam, wheel_axle, wheel_diam),
            link,
        )


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle config file (TOML, see ``configs/vehicles/``).

    Raises:
        ConfigError: naming the file, the key and the bad value.
    """
    root = read_toml(path)
    return vehicle_from_table(root)


def vehicle_from_table(root: Table) -> Vehicle:
    """Build a :class:`Vehicle` from a parsed config table."""
    root.reject_unknown(
        {"name", "geometry", "mass", "motors", "drivetrain_friction", "contact", "encoders"}
    )
    geo, mass, motors = root.table("geometry"), root.table("mass"), root.table("motors")
    fric, contact = root.table("drivetrain_friction"), root.table("contact")
    enc = root.table("encoders")
    geo.reject_unknown(
        {
            "platform_radius",
            "wheel_radius",
            "caster_offset",
            "caster_distance",
            "caster_angles_deg",
            "steer_axis_drop",
        }
    )
    mass.reject_unknown({"total", "wheel", "steer_link", "chassis_height", "wheel_width"})
    motors.reject_unknown({"roll_torque_max", "steer_torque_max"})
    fric.reject_unknown(
        {"roll_viscous", "roll_coulomb", "steer_viscous", "steer_coulomb", "coulomb_smoothing"}
    )
    contact.reject_unknown({"mu", "gravity"})
    enc.reject_unknown({"counts_per_rev"})
    angles = geo.numbers("caster_angles_deg", 4)
    if len({round(a % 360.0, 6) for a in angles}) != 4:
        raise geo.error("caster_angles_deg", "must be four distinct angles", angles)
    offset = geo.positive("caster_offset")
    wheel_radius = geo.positive("wheel_radius")
    try:
        vehicle = _vehicle_of(
            root, geo, mass, motors, fric, contact, enc, angles, offset, wheel_radius
        )
    except InputError as exc:  # an upper bound: name the file's key
        key = _FIELD_KEYS.get(exc.argument, exc.argument)
        raise ConfigError(root.path, key, str(exc).removeprefix(f"{exc.argument}: ")) from None
    if vehicle.inertias.chassis_mass <= 0.0:
        raise mass.error("total", "must exceed the mass of the four casters", vehicle.total_mass)
    if vehicle.caster_distance >= vehicle.platform_radius:
        raise geo.error(
            "caster_distance", "must be inside the platform radius", vehicle.caster_distance
        )
    return vehicle


def _vehicle_of(
    root: Table,
    geo: Table,
    mass: Table,
    motors: Table,
    fric: Table,
    contact: Table,
    enc: Table,
    angles: ArrayLike,
    offset: float,
    wheel_radius: float,
) -> Vehicle:
    return Vehicle(
        name=root.string("name"),
        platform_radius=geo.positive("platform_radius"),
        wheel_radius=wheel_radius,
        caster_offset=offset,
        caster_distance=geo.positive("caster_distance"),
        caster_angles=tuple(np.radians(angles)),
        steer_axis_drop=geo.positive("steer_axis_drop"),
        total_mass=mass.positive("total"),
        wheel_mass=mass.positive("wheel"),
        steer_link_mass=mass.positive("steer_link"),
        chassis_height=mass.positive("chassis_height"),
        wheel_width=mass.positive("wheel_width"),
        roll_torque_max=motors.positive("roll_torque_max"),
        steer_torque_max=motors.positive("steer_torque_max"),
        roll_viscous=fric.nonnegative("roll_viscous", 0.0),
        roll_coulomb=fric.nonnegative("roll_coulomb", 0.0),
        steer_viscous=fric.nonnegative("steer_viscous", 0.0),
        steer_coulomb=fric.nonnegative("steer_coulomb", 0.0),
        coulomb_smoothing=fric.positive("coulomb_smoothing", 0.05),
        mu=contact.positive("mu"),
        gravity=contact.positive("gravity", 9.81),
        counts_per_rev=enc.integer("counts_per_rev", low=1),
        source=root.path,
    )


def vehicle_of_experiment(root: Table) -> Vehicle:
    """The vehicle named by an experiment file's ``vehicle`` key (relative to that file).

    Raises:
        ConfigError: the key is missing, the file does not exist or is invalid.
    """
    vehicle_file = Path(root.string("vehicle"))
    if not vehicle_file.is_absolute():
        vehicle_file = Path(root.path).parent / vehicle_file
    if not vehicle_file.exists():
        raise root.error("vehicle", "no such vehicle file", str(vehicle_file))
    return load_vehicle(vehicle_file)
