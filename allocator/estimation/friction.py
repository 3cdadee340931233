"""Online friction estimate per wheel, from the encoders and the commanded torques only
(docs/estimator.md, "Friction"; issue 13 item 2).

Each period, for every joint j, a momentum observer estimates the torque the ground
takes from the joint, the external torque of eq. (8) ``T_i = D_i wddot_i + J_h^T f_i +
M_i`` solved for ``J_h^T f_i`` without differentiating the encoders:

.. math::

    p_j = D_j \\dot w_j, \\qquad
    r_j = K \\Big( \\int_0^t (\\tau_j - M_{f,j}(\\dot q_j) - r_j)\\, dt - (p_j - p_j(0)) \\Big)

so ``dr/dt = K (J_h^T f - r)``: r is the external torque through a first-order filter
of bandwidth K (``observer_bandwidth``). ``D_j`` is the wheel's spin inertia for a
rolling joint and the caster's inertia about its steering axis for a steering joint,
whose rate in the world is ``w = phidot + psidot`` (the holonomic constraint
``eta = phi + psi``). ``tau`` is the torque commanded in the previous period (applied
until this frame), ``M_f`` the drive-train friction model of the vehicle. The contact
force of caster i (longitudinal, lateral) is then ``f_i = (r_roll / r, r_steer / b)``.

The normal loads carry the weight and the load transfer of the body's acceleration
``a`` at the centre-of-mass height ``H`` (:attr:`Vehicle.com_height`): N is the
least-norm solution of ``sum N_i = m g``, ``sum N_i x_i = -m H a_x``,
``sum N_i y_i = -m H a_y``, with (x_i, y_i) the contact points in L (the steering axis
minus the trail b along the caster's heading phi_i), at least
:data:`MIN_LOAD_FRACTION` of the static share. ``a`` is the acceleration the
estimated forces give the body, ``m a = (C^T r)_{x,y}`` (the wrench of eq. 12), so it
carries the forces' own lag and needs no differentiated twist.

The measurement ``m_i = |f_i| / N_i`` is

* while the wheel slips (a joint of it outside the estimator's subset, its slip
  magnitude ``hypot(s_roll, s_steer)`` at least ``slip_threshold``, and its contact
  dissipating, ``sum_j r_j dqdot_j > 0`` with the excess rates ``dqdot_j`` of the slip
  ratios): ``mu_i N_i`` by Coulomb's law, and the estimate follows it with time
  constant ``slip_time_constant``;
* while it grips: a lower bound, ``mu_i >= m_i``, and the estimate is raised to it;
* without evidence (no slip for ``hold_time``): the estimate relaxes toward the nominal
  mu with time constant ``recovery_time``.

The estimate stays within ``[mu_floor, mu_nominal]``: the configured mu is its upper
end. The qp mode's pyramids use ``mu_i (1 - margin)`` when ``use_in_qp`` is set.

**Distrust** (``distrust_below``; docs/estimator.md, eq. N8): a wheel whose estimate is
below ``distrust_below`` times the nominal mu while every other wheel's is at least
``distrust_others`` times it is *distrusted*: the controller tells the slip estimator,
whose subset choice then ranks subsets with that wheel's joints after those without
(as for a held joint) from the next frame. A wheel on ice slips in small repeated
bursts that the consensus test admits one at a time; its friction estimate remembers
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from allocator.errors import InputError, shown
from allocator.linalg import solve3
from allocator.model.kinematics import N_CASTERS, N_JOINTS, ROLL, STEER
from allocator.model.vehicle import Vehicle
from allocator.validation import as_flag, as_nonnegative, as_positive, check_at_most

#: upper ends of :class:`FrictionConfig`'s numbers, in their units
FRICTION_RANGES = {
    "observer_bandwidth": 1e3,  # [1/s]
    "slip_threshold": 10.0,  # [-]
    "slip_time_constant": 100.0,  # [s]
    "hold_time": 1e3,  # [s]
    "recovery_time": 1e3,  # [s]
    "mu_floor": 1.0,  # [-]
    "distrust_below": 1.0,  # [-]
    "distrust_others": 1.0,  # [-]
}
#: [-] smallest normal load of a wheel, as a fraction of its static share: load transfer
#: beyond it would lift the wheel, which this model does not describe
MIN_LOAD_FRACTION = 0.1


@dataclass(frozen=True)
class FrictionConfig:
    """Settings of :class:`FrictionEstimator` (the ``[controller.friction]`` table).

    Attributes:
        use_in_qp: the qp mode's pyramids use the estimate (``mu_i (1 - margin)``)
            instead of the configured mu.
        margin: fraction of the estimate kept in reserve by the pyramids [-], in [0, 1).
        observer_bandwidth: K of the momentum observer and of the acceleration
            filter [1/s].
        slip_threshold: slip magnitude ``hypot(s_roll, s_steer)`` from which a wheel
            outside the estimator's subset counts as slipping [-].
        slip_time_constant: time constant of the estimate following the measurement
            while a wheel slips [s].
        hold_time: time after the last slip during which the estimate does not
            relax [s].
        recovery_time: time constant of the relaxation toward the nominal mu [s].
        mu_floor: smallest estimate [-], in (0, 1].
        distrust_below: a wheel whose estimate is below this fraction of the nominal
            mu is distrusted (module doc) [-]; 0 disables the distrust. Default 0.25
            (measured in docs/estimator.md, eq. N8).
        distrust_others: ... while every other wheel's estimate is at least this
            fraction of the nominal mu [-] (one wheel stands out; with several wheels
            low the slips are spread and the consensus test alone decides).

    Ranges: every number finite, the times and K > 0, ``distrust_below`` in [0, 1],
    ``distrust_others`` in (0, 1], at most :data:`FRICTION_RANGES`.
    """

    use_in_qp: bool = True
    margin: float = 0.0
    observer_bandwidth: float = 20.0
    slip_threshold: float = 0.02
    slip_time_constant: float = 0.01
    hold_time: float = 0.5
    recovery_time: float = 0.5
    mu_floor: float = 0.01
    distrust_below: float = 0.25
    distrust_others: float = 0.5

    def __post_init__(self) -> None:
        as_flag("use_in_qp", self.use_in_qp)
        margin = as_nonnegative("margin", self.margin)
        if margin >= 1.0:
            raise InputError("margin", f"must be < 1. Got: {shown(self.margin)}")
        for name, high in FRICTION_RANGES.items():
            check = as_nonnegative if name in ("hold_time", "distrust_below") else as_positive
            check_at_most(name, check(name, getattr(self, name)), high)


class FrictionEstimate(NamedTuple):
    """One period of the friction estimate, per wheel in caster order.

    Attributes:
        mu: (4,) estimated friction coefficient mu_i [-].
        measured: (4,) this period's ``|f_i| / N_i`` [-] (mu_i while slipping, a lower
            bound while gripping).
        contact_force: (4, 2) estimated contact force (longitudinal, lateral) in the
            caster's heading frame [N] (eq. 8), as the ground takes it from the wheel.
        normal_load: (4,) estimated normal load N_i [N].
        slipping: (4,) bool, the wheel counted as slipping this period.
        distrusted: (4,) bool, the wheel distrusted from the next frame (at most one;
            ``distrust_below``).
    """

    mu: NDArray[np.float64]
    measured: NDArray[np.float64]
    contact_force: NDArray[np.float64]
    normal_load: NDArray[np.float64]
    slipping: NDArray[np.bool_]
    distrusted: NDArray[np.bool_]


def joint_inertias(vehicle: Vehicle) -> NDArray[np.float64]:
    """(8,) D_j of eq. (8) [kg m^2]: the wheel's spin inertia (rolling joints) and the
    caster's inertia about its steering axis (steering joints: the link and the wheel
    about their centres of mass, plus their masses at their trails b/2 and b)."""
    inertia = vehicle.inertias
    b = vehicle.caster_offset
    steer = (
        inertia.steer_link_moment[2]
        + inertia.wheel_moment[2]
        + vehicle.steer_link_mass * (b / 2) ** 2
        + vehicle.wheel_mass * b**2
    )
    values = np.empty(N_JOINTS)
    values[ROLL], values[STEER] = inertia.wheel_moment[1], steer
    return values


class FrictionEstimator:
    """The friction estimate of every wheel (module doc), one :meth:`update` per period.

    Args:
        vehicle: the vehicle description.
        config: settings (defaults if None).
        mu_nominal: the configured mu [-], the estimate's start and upper end; None ->
            ``vehicle.mu``.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        config: FrictionConfig | None = None,
        mu_nominal: float | None = None,
        slip_floor: tuple[float, float] = (0.5, 0.5),
    ) -> None:
        self.vehicle = vehicle
        self.config = config or FrictionConfig()
        self.mu_nominal = float(vehicle.mu if mu_nominal is None else mu_nominal)
        self.inertia = joint_inertias(vehicle)
        beta = np.asarray(vehicle.caster_angles, dtype=float)
        self.axis = vehicle.caster_distance * np.stack([np.cos(beta), np.sin(beta)], axis=1)
        self.contact_arm = np.empty(N_JOINTS)  # r for rolling, b for steering joints
        self.contact_arm[ROLL] = vehicle.wheel_radius
        self.contact_arm[STEER] = vehicle.caster_offset
        self.slip_floor = np.empty(N_JOINTS)  # the estimator's slip-ratio floors
        self.slip_floor[ROLL], self.slip_floor[STEER] = slip_floor
        self.mu_floor = min(self.config.mu_floor, self.mu_nominal)
        self.reset()

    def reset(self) -> None:
        """Forget every period: the estimate back at the nominal mu, the observer at rest."""
        self.mu = np.full(N_CASTERS, self.mu_nominal)
        self._since_slip = np.full(N_CASTERS, math.inf)  # [s] since the last slip
        self._started = False
        self._momentum0 = np.zeros(N_JOINTS)
        self._integral = np.zeros(N_JOINTS)  # [N m s]
        self._external = np.zeros(N_JOINTS)  # r [N m]
        self._rate_prev = np.zeros(N_JOINTS)
        self._command = np.zeros(N_JOINTS)  # the torques applied until the next frame

    def command(self, torques: NDArray[np.float64]) -> None:
        """The motor torques [N m] (8,) commanded this period (applied until the next
        frame): the observer's input at the next :meth:`update`."""
        self._command = np.array(torques, dtype=float)

    def update(
        self,
        qdot: NDArray[np.float64],
        steer: NDArray[np.float64],
        jac: NDArray[np.float64],
        twist: NDArray[np.float64],
        rate_pred: NDArray[np.float64],
        slip: NDArray[np.float64],
        subset: NDArray[np.bool_],
        dt: float,
    ) -> FrictionEstimate:
        """The estimate after one encoder frame.

        Args:
            qdot: (8,) measured joint rates [rad/s].
            steer: (4,) steering angles phi_i [rad].
            jac: C (8, 3) at ``steer``.
            twist: (3,) estimated body twist (vx, vy, wz) [m/s, m/s, rad/s] in L.
            rate_pred: (8,) joint rates predicted from ``twist`` [rad/s].
            slip: (8,) the estimator's slip ratios [-].
            subset: (8,) bool, the joints the estimator's twist used.
            dt: time since the previous frame [s].
        """
        cfg = self.config
        world_rate = qdot.copy()
        world_rate[STEER] += twist[2]  # eta = phi + psi
        momentum = self.inertia * world_rate
        if self._started:
            driving = self._command - self.vehicle.friction_torque(self._rate_prev)
            self._integral += (driving - self._external) * dt
            self._external = cfg.observer_bandwidth * (
                self._integral - (momentum - self._momentum0)
            )
        else:
            self._started = True
            self._momentum0 = momentum
        self._rate_prev = qdot.copy()

        force = (self._external / self.contact_arm).reshape(N_CASTERS, 2)
        # the body's acceleration from the same forces: m a = (C^T r)_xy (eq. 12's C^T)
        accel = (jac.T @ self._external)[:2] / self.vehicle.total_mass
        load = self.normal_loads(steer, accel)
        measured = np.hypot(force[:, 0], force[:, 1]) / load

        sigma = np.hypot(slip[ROLL], slip[STEER])
        outside = ~(subset[ROLL] & subset[STEER])
        excess = slip * np.maximum(np.abs(rate_pred), self.slip_floor)  # [rad/s]
        power = self._external * excess  # [W] into the contact, per joint
        dissipating = power[ROLL] + power[STEER] > 0.0
        slipping = outside & (sigma >= cfg.slip_threshold) & dissipating
        follow = -math.expm1(-dt / cfg.slip_time_constant)
        relax = -math.expm1(-dt / cfg.recovery_time)
        mu, since = self.mu, self._since_slip
        since = np.where(slipping, 0.0, since + dt)
        gripping = np.maximum(mu, measured)
        recovering = np.where(
            since > cfg.hold_time, gripping + relax * (self.mu_nominal - gripping), gripping
        )
        mu = np.where(slipping, mu + follow * (measured - mu), recovering)
        self.mu = np.minimum(np.maximum(mu, self.mu_floor), self.mu_nominal)
        self._since_slip = since
        return FrictionEstimate(
            self.mu.copy(), measured, force, load, slipping, self.distrusted(self.mu)
        )

    def distrusted(self, mu: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(4,) bool: the wheel the estimates ``mu`` (4,) [-] single out (eq. N8): below
        ``distrust_below`` times the nominal mu, every other one at least
        ``distrust_others`` times it; none if no wheel does."""
        cfg, nominal = self.config, self.mu_nominal
        low = mu < cfg.distrust_below * nominal
        high = mu >= cfg.distrust_others * nominal
        if low.sum() == 1 and high[~low].all():
            return low
        return np.zeros(N_CASTERS, dtype=bool)

    def normal_loads(
        self, steer: NDArray[np.float64], accel: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(4,) normal loads N_i [N] at the contact points of the steering angles phi_i
        (4,) [rad] under the body acceleration (a_x, a_y) (2,) [m/s^2] in L (module doc)."""
        v = self.vehicle
        x = self.axis[:, 0] - v.caster_offset * np.cos(steer)
        y = self.axis[:, 1] - v.caster_offset * np.sin(steer)
        balance = np.stack([np.ones(N_CASTERS), x, y])  # (3, 4)
        weight = v.total_mass * v.gravity
        tilt = -v.total_mass * v.com_height
        rhs = np.array([weight, tilt * accel[0], tilt * accel[1]])
        multipliers = solve3(balance @ balance.T, rhs)
        static = v.normal_load_static
        if multipliers is None:
            return static.copy()
        return np.maximum(balance.T @ multipliers, MIN_LOAD_FRACTION * static)

    def pyramid_loads(self, estimate: FrictionEstimate, mu_pyramid: float) -> NDArray[np.float64]:
        """(4,) the normal loads [N] to give a QP whose pyramids are built on
        ``mu_pyramid N_i``, so that they bound each wheel by ``mu_i (1 - margin) N_i``."""
        scale = estimate.mu * ((1.0 - self.config.margin) / mu_pyramid)
        return estimate.normal_load * scale


def as_friction_config(value: object) -> FrictionConfig:
    """``value`` if it is a :class:`FrictionConfig`, the defaults if None.

    Raises:
        InputError: naming ``friction``.
    """
    if value is None:
        return FrictionConfig()
    if not isinstance(value, FrictionConfig):
        raise InputError("friction", f"must be a FrictionConfig. Got: {shown(value)}")
    return value
