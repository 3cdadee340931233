"""Encoder-only estimation of the body twist, the joint slip ratios and the pose
(paper eq. 14-18 and 23).

Any 3 rows of C with an invertible 3x3 block give a twist from their 3 measured
joint rates (eq. 14, 15); 8 joints give 56 triples. A subset of M >= 4 joints
none of which slips yields identical triple estimates: zero variance up to
encoder noise (eq. 16, 17). The estimate is the least-squares twist on the chosen
subset's rows (eq. 18). The paper's open points are settled as follows (each is a
field of :class:`EstimatorConfig`; docs/estimator.md has the reasoning):

* **Variance scaling.** Twists are compared in ``z = (vx, vy, L wz)`` [m/s] with
  ``L = h`` (the caster distance) by default: a yaw rate counts as the speed it
  gives the steering axes.
* **Near-singular triples** are skipped, never inverted: a triple counts only if
  its rows' normalized volume ``|det| / prod ||row||`` (in noise-weighted rows) is
  at least ``min_volume``.
* **Choice of M** is a consensus test: the largest M for which some subset's
  triple variance is explained by encoder noise, ``var_p <= k^2 noise_p``, where
  ``noise_p`` is the mean propagated noise variance of that subset's triples;
  within that M, the subset of least variance (eq. 16). If no subset passes, the
  least-variance subset of M = 4 is used and ``consensus`` is False. With
  ``subset_order = "wheels"`` the passing subsets rank by the number of wheels with a
  joint left out instead of by M (a creeping wheel then goes out whole rather than one
  gripping joint with a biased yaw rate; docs/estimator.md, eq. N9).
* **Slip-ratio guard.** ``s_j = (qdot_meas - qdot_pred) / max(|qdot_pred|, floor_j)``,
  clipped to ``[-slip_max, slip_max]``: the paper's eq. (23) where the predicted
  rate is large, a scaled rate error where it is near zero (steering joints). The
  sign is that of the excess rate, so a wheel spun up by a positive torque has a
  positive slip whichever way the vehicle moves (see the allocation's K_1 sign).
* **Pose** is the integral of the estimated twist (midpoint heading).
* **Window** (our addition). Rates from count differences over one 1 ms period
  carry a quantization noise (0.016 rad/s here) larger than the slow slips that
  make dead reckoning drift. The subset test and the slip ratios therefore use
  rates from position differences across a window of recent frames (with C averaged
  over the same frames), whose noise falls as 1 / span; the twist fed back is still
  the least squares on the current frame's rates over the chosen subset, so it has
  no lag. By default the window is set in time from the encoder resolution: the
  shortest span whose windowed rate noise of a rolling joint, in contact speed,
  is at most ``window_speed_noise`` (1 mm/s), and at least :data:`MIN_WINDOW_TIME`
  (10 ms: 10 frames at 1 kHz for fine encoders, 35 ms at 4096 and 138 ms at 1024
  counts/rev). ``window = N`` fixes it to N frames; ``window = 1`` is the paper's
  per-frame estimator.
* **Noise model.** A windowed difference of two quantized readings has variance
  ``2 sigma_a^2`` (``sigma_a`` one count / sqrt(12), or the configured angle noise);
  the consensus threshold is the variance of the triple estimates that this noise
  alone gives, accounting for the triples sharing joints (docs/estimator.md, eq. N1-N3).
* **Hysteresis** (``hold_time``): a joint left out of the subset with a significant
  excess rate is held out while its accumulated angle discrepancy keeps growing, and
  released after agreeing for ``hold_time`` (docs/estimator.md). A wheel held again
  soon after its release is held ``hold_growth`` times longer, up to ``hold_cap``
  times ``hold_time``; each clean stretch as long as its hold shortens it again
  (docs/estimator.md, eq. N6).
* **Distrust** (:meth:`SlipEstimator.distrust`): the caller may name a wheel whose
  joints rank as held ones whatever the hysteresis says; the controller names the
  wheel its friction estimate finds far below the others (docs/estimator.md, eq. N8).
* **Rates for the friction feedforward** (``smooth_rates``): where the window was
  lengthened (coarse encoders) the controller's ``M_f(qdot)`` is fed the window's
  position differences, not the frame's count differences (docs/estimator.md, eq. N7).

An update is about 90 vectorized numpy calls over index tables precomputed once
(56 triples, 163 subsets, a 163x56 membership matrix), no Python loop over them.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.errors import InputError, shown
from allocator.estimation.odometry import integrate_pose, wrap_angle
from allocator.linalg import solve3
from allocator.model.kinematics import N_JOINTS, ROLL, STEER
from allocator.model.vehicle import Vehicle
from allocator.validation import (
    as_number,
    as_period,
    as_positive,
    as_vector,
    check_at_most,
)

TRIPLES = np.array(list(itertools.combinations(range(N_JOINTS), 3)))  # (56, 3)
SUBSETS = [s for m in range(N_JOINTS, 3, -1) for s in itertools.combinations(range(N_JOINTS), m)]
SUBSET_MASKS = np.zeros((len(SUBSETS), N_JOINTS), dtype=bool)  # (163, 8), largest M first
for _p, _s in enumerate(SUBSETS):
    SUBSET_MASKS[_p, list(_s)] = True
SUBSET_SIZES = SUBSET_MASKS.sum(axis=1)  # (163,)
# MEMBERSHIP[p, m]: triple m lies inside subset p
MEMBERSHIP = SUBSET_MASKS[:, TRIPLES].all(axis=2).astype(float)  # (163, 56)


def _cofactor_gathers() -> NDArray[np.float64]:
    """Flat indices into a (8, 3) row array giving, per triple, the four factors of
    its cofactor rows: row k of the cofactor matrix is row (k+1) x row (k+2)."""
    nxt1, nxt2 = TRIPLES[:, [1, 2, 0]], TRIPLES[:, [2, 0, 1]]  # (56, 3) row indices
    col1, col2 = np.array([1, 2, 0]), np.array([2, 0, 1])  # cross-product columns
    flat = [
        3 * nxt1[:, :, None] + col1,
        3 * nxt2[:, :, None] + col2,
        3 * nxt1[:, :, None] + col2,
        3 * nxt2[:, :, None] + col1,
    ]
    return np.stack(flat).reshape(4, -1)  # (4, 504)


# rows 0-3: cofactor factors; row 4: each triple's own rows (for det and row norms)
_TRIPLE_GATHER = np.vstack([_cofactor_gathers(), (3 * TRIPLES[:, :, None] + np.arange(3)).ravel()])
# subset choice: passing subsets rank by decreasing M, failing ones after them (M = 4 first)
_TIER_PASSED = (N_JOINTS - SUBSET_SIZES).astype(float)
# subset_order = "wheels": passing subsets rank by the wheels with a joint left out instead
_TIER_WHEELS = (~SUBSET_MASKS).reshape(-1, N_JOINTS // 2, 2).any(axis=2).sum(axis=1).astype(float)
#: values of :attr:`EstimatorConfig.subset_order`
SUBSET_ORDERS = ("joints", "wheels")
_TIER_FAILED = np.where(SUBSET_SIZES == 4, 10.0, 100.0)
# _SELECT[p] = [mask of subset p; all joints], to sum least-squares terms in one matmul
_SELECT = np.stack([SUBSET_MASKS, np.ones_like(SUBSET_MASKS)], axis=1).astype(float)  # (163, 2, 8)
# _SUBSET_OF_BITS[sum_j 2^j mask_j] = the index of that subset (-1 for M < 4)
_BITS = 1 << np.arange(N_JOINTS)
_SUBSET_OF_BITS = np.full(1 << N_JOINTS, -1)
_SUBSET_OF_BITS[SUBSET_MASKS @ _BITS] = np.arange(len(SUBSETS))
# flat indices into a (56, 8 * 3) array: triple m's map dX_m/dy_k goes to joint TRIPLES[m, k]
_SCATTER = (
    np.arange(len(TRIPLES))[:, None, None] * 3 * N_JOINTS + 3 * TRIPLES[:, :, None] + np.arange(3)
).ravel()  # (504,)


#: [frames] longest estimator window (10 s at 1 kHz; the paper's is 1)
MAX_WINDOW = 10_000
#: most joints the hysteresis holds out at once (one wheel); with more held, the
#: slips are spread over the wheels and a hold would lock the estimate onto wheels
#: that slide together (docs/estimator.md, eq. N4): the consensus test alone decides
MAX_HELD = 2
#: default ``hold_time`` in spans of a window set in time [-]
HOLD_WINDOWS = 4.0
#: [-] upper ends of ``hold_growth`` and ``hold_cap``
MAX_HOLD_GROWTH = 16.0
MAX_HOLD_CAP = 1e3
#: [s] shortest window set in time (``window = None``): 10 frames at 1 kHz
MIN_WINDOW_TIME = 0.01
#: [s] longest window set in time
MAX_WINDOW_TIME = 1.0
#: upper ends of :class:`EstimatorConfig`'s numbers, in their units: far beyond any
#: sensible value, below the ones that overflow the noise model
ESTIMATOR_RANGES = {
    "consensus_factor": 1e3,  # [-]
    "rate_noise_floor": 1e2,  # [rad/s]
    "roll_slip_floor": 1e3,  # [rad/s]
    "steer_slip_floor": 1e3,  # [rad/s]
    "slip_max": 1e3,  # [-]
    "spike_gate": 1e9,  # [-]
    "hold_time": 60.0,  # [s]
    "hold_gate": 1e3,  # [-]
    "hold_growth": MAX_HOLD_GROWTH,  # [-]
    "hold_cap": MAX_HOLD_CAP,  # [-]
    "window_speed_noise": 1.0,  # [m/s]
    "length_scale": 1e2,  # [m]
    "roll_angle_noise": 1.0,  # [rad]
    "steer_angle_noise": 1.0,  # [rad]
}


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of :class:`SlipEstimator` (units in brackets).

    Attributes:
        length_scale: L [m] weighting yaw rate against speed; None -> caster distance h.
        min_volume: normalized volume below which a triple is skipped [-], in (0, 1).
        consensus_factor: k of the consensus test ``var <= k^2 noise`` [-].
        window: frames over which the subset is chosen and the slip measured [-];
            1 is the paper's per-frame estimator; None (default): set in time from
            the encoder resolution (``window_speed_noise``, module doc).
        window_speed_noise: with ``window = None``, the windowed rate noise of a
            rolling joint in contact speed that sets the window's span [m/s]:
            ``T = sqrt(2) r sigma_roll / window_speed_noise`` within
            [:data:`MIN_WINDOW_TIME`, :data:`MAX_WINDOW_TIME`].
        roll_angle_noise: std of a rolling joint's position reading [rad]; None ->
            the quantization of ``counts_per_rev`` (one count / sqrt(12)).
        steer_angle_noise: same for steering joints [rad].
        rate_noise_floor: added in quadrature to the rate noise std [rad/s].
        roll_slip_floor: slip-ratio denominator floor of rolling joints [rad/s].
        steer_slip_floor: same for steering joints [rad/s].
        slip_max: slip ratios are clipped to +-slip_max [-].
        hold_time: hysteresis [s]: a joint left out of the chosen subset stays out
            until its windowed rate has agreed with the subset's twist for ``hold_time``
            (its accumulated angle discrepancy within ``hold_gate`` times the noise
            of an angle difference, docs/estimator.md); 0 disables the hold. None
            (default): :data:`HOLD_WINDOWS` spans of a window set in time longer
            than :data:`MIN_WINDOW_TIME` (coarse encoders: 0.14 s at 4096, 0.55 s at
            1024 counts/rev), else none (fine encoders, a window of ``window`` frames).
        hold_gate: a joint left out of the subset is held (``hold_time``) when its
            windowed excess rate exceeds ``hold_gate`` rate-noise stds [-]: a slip,
            not a noise-level exclusion.
        hold_growth: a wheel whose joint is held again within its current hold
            length of the wheel's last release is held ``hold_growth`` times longer
            than before [-] (docs/estimator.md, eq. N6: per wheel, while at most
            :data:`MAX_HELD` joints are held); each clean stretch of the current hold
            length divides it again. 1 disables the growth (every hold lasts
            ``hold_time``).
        hold_cap: the longest hold, in multiples of ``hold_time`` [-].
        smooth_rates: the joint rates the controller's drive-train friction
            feedforward ``M_f(qdot)`` is fed (:attr:`SlipEstimator.feedforward_rates`):
            the window's position differences (True) or the frame's rates (False).
            None (default): the window's where the window set in time was lengthened
            beyond :data:`MIN_WINDOW_TIME` (coarse encoders, whose per-frame count
            differences make ``tanh(qdot / coulomb_smoothing)`` a train of full
            Coulomb torques; docs/estimator.md, eq. N7), else the frame's.
        subset_order: the first key of the choice among the subsets that pass the
            consensus test: ``"joints"`` (default), the most joints (eq. 16's largest M);
            ``"wheels"``, the fewest wheels with a joint left out (a whole wheel out
            ranks with one of its joints out), then, as for either, the least variance
            (docs/estimator.md, eq. N9).
        spike_gate: when a joint of the chosen subset has a current rate off the
            subset's twist by more than ``spike_gate`` rate-noise stds, the frame's
            twist is the window's instead (an encoder glitch: the windowed subset
            test cannot see a one-frame rate spike) [-]; ``inf`` disables the gate.

    Ranges (issue 14; from a file, in code): every number finite and > 0, at most
    :data:`ESTIMATOR_RANGES` (``window`` at most :data:`MAX_WINDOW` frames: it sizes
    the estimator's buffers; None or an integer), ``min_volume < 1``; ``hold_time``
    in [0, 60] s; ``hold_growth`` in [1, 16], ``hold_cap`` in [1, 1000].
    """

    length_scale: float | None = None
    min_volume: float = 0.05
    consensus_factor: float = 2.2
    window: int | None = None
    window_speed_noise: float = 1e-3
    roll_angle_noise: float | None = None
    steer_angle_noise: float | None = None
    rate_noise_floor: float = 1e-3
    roll_slip_floor: float = 0.5
    steer_slip_floor: float = 0.5
    slip_max: float = 10.0
    spike_gate: float = 8.0
    hold_time: float | None = None
    hold_gate: float = 4.0
    hold_growth: float = 1.0
    hold_cap: float = 16.0
    smooth_rates: bool | None = None
    subset_order: str = "joints"

    def __post_init__(self) -> None:
        for name in (
            "min_volume",
            "consensus_factor",
            "rate_noise_floor",
            "roll_slip_floor",
            "steer_slip_floor",
            "slip_max",
            "spike_gate",
            "window_speed_noise",
            "hold_gate",
        ):
            value = as_positive(name, getattr(self, name))
            if name in ESTIMATOR_RANGES:
                check_at_most(name, value, ESTIMATOR_RANGES[name])
        if self.window is not None:
            if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
                raise InputError("window", f"must be an integer >= 1. Got: {shown(self.window)}")
            check_at_most("window", self.window, MAX_WINDOW)
        for name in ("length_scale", "roll_angle_noise", "steer_angle_noise"):
            if getattr(self, name) is not None:
                check_at_most(name, as_positive(name, getattr(self, name)), ESTIMATOR_RANGES[name])
        if self.hold_time is not None:
            hold = as_number("hold_time", self.hold_time, low=0.0)
            check_at_most("hold_time", hold, ESTIMATOR_RANGES["hold_time"])
        for name in ("hold_growth", "hold_cap"):
            value = as_number(name, getattr(self, name), low=1.0)
            check_at_most(name, value, ESTIMATOR_RANGES[name])
        if self.min_volume >= 1.0:
            raise InputError("min_volume", f"must be < 1. Got: {self.min_volume}")
        if self.smooth_rates is not None and not isinstance(self.smooth_rates, bool):
            raise InputError(
                "smooth_rates", f"must be true, false or unset. Got: {shown(self.smooth_rates)}"
            )
        if self.subset_order not in SUBSET_ORDERS:
            raise InputError(
                "subset_order",
                f"must be one of {', '.join(SUBSET_ORDERS)}. Got: {shown(self.subset_order)}",
            )


class Estimate(NamedTuple):
    """One estimator update. Frames: body L for twists, world W for the pose.

    Attributes:
        twist: (3,) body twist (vx, vy, wz) [m/s, m/s, rad/s] from the chosen subset (eq. 18).
        twist_naive: (3,) least squares over all 8 joints (the classic odometry).
        pose: (3,) integrated pose (x, y, psi) [m, m, rad] in W.
        slip: (8,) slip ratio per joint [-] over the window (module doc: guard, sign).
        subset: (8,) bool, joints used for ``twist``.
        variance: triple variance of the chosen subset [(m/s)^2] (eq. 17).
        noise_variance: the encoder noise's share of that variance [(m/s)^2].
        consensus: True if the chosen subset passed the consensus test.
        joint_rate_pred: (8,) joint rates predicted from ``twist`` and the frame's C [rad/s].
        jacobian: C (8, 3) at the frame's steering angles.
    """

    twist: NDArray[np.float64]
    twist_naive: NDArray[np.float64]
    pose: NDArray[np.float64]
    slip: NDArray[np.float64]
    subset: NDArray[np.bool_]
    variance: float
    noise_variance: float
    consensus: bool
    joint_rate_pred: NDArray[np.float64]
    jacobian: NDArray[np.float64]

    @property
    def subset_size(self) -> int:
        """M, the number of joints used."""
        return int(self.subset.sum())


class SlipEstimator:
    """Twist, slip and pose from the 8 encoders alone.

    Args:
        vehicle: the vehicle description.
        config: settings; defaults documented in :class:`EstimatorConfig`.
        pose: initial pose (x, y, psi) in W [m, m, rad].
    """

    def __init__(
        self,
        vehicle: Vehicle,
        config: EstimatorConfig | None = None,
        pose: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        self.vehicle = vehicle
        self.config = config or EstimatorConfig()
        length = self.config.length_scale or vehicle.caster_distance
        self._to_scaled = np.array([1.0, 1.0, length])  # nu -> z
        self._slip_floor = np.empty(N_JOINTS)
        self._slip_floor[ROLL] = self.config.roll_slip_floor
        self._slip_floor[STEER] = self.config.steer_slip_floor
        quantization = 2.0 * np.pi / vehicle.counts_per_rev / np.sqrt(12.0)  # [rad]
        self._angle_noise = np.empty(N_JOINTS)
        self._angle_noise[ROLL] = self.config.roll_angle_noise or quantization
        self._angle_noise[STEER] = self.config.steer_angle_noise or quantization
        #: [s] the window's span when set in time (``window = None``), else None
        self.window_time: float | None = None
        if self.config.window is None:
            span = np.sqrt(2.0) * vehicle.wheel_radius * float(self._angle_noise[ROLL][0])
            span /= self.config.window_speed_noise
            self.window_time = min(max(span, MIN_WINDOW_TIME), MAX_WINDOW_TIME)
        self._window_time = self.window_time or 0.0
        #: [s] the hysteresis' agreeing time (``hold_time``, or its default)
        hold_time = self.config.hold_time
        if hold_time is None:  # a hold where the window had to be lengthened (coarse)
            coarse = self._window_time > MIN_WINDOW_TIME
            hold_time = HOLD_WINDOWS * self._window_time if coarse else 0.0
        self.hold_time: float = hold_time
        self._growth = self.hold_time > 0.0 and self.config.hold_growth != 1.0
        #: whether :attr:`feedforward_rates` are the window's (``smooth_rates``, resolved)
        self.smooth_rates: bool = (
            self._window_time > MIN_WINDOW_TIME
            if self.config.smooth_rates is None
            else self.config.smooth_rates
        )
        #: (8,) the joint rates of the last update for the friction feedforward [rad/s]:
        #: the window's position differences if :attr:`smooth_rates`, else the frame's
        self.feedforward_rates = np.zeros(N_JOINTS)
        self._noise_cache: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._min_volume2 = self.config.min_volume**2
        self._consensus2 = self.config.consensus_factor**2
        # the passing subsets' first key (subset_order): joints left out, or wheels touched
        self._tier_passed = _TIER_WHEELS if self.config.subset_order == "wheels" else _TIER_PASSED
        # [rad^2] an angle discrepancy's noise: two readings each of the measured and
        # of the predicted angle
        self._hold_noise2 = 4.0 * self._angle_noise**2
        self._hold_gate2 = self.config.hold_gate**2
        self.reset(pose)

    def reset(self, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Restart at ``pose`` (x, y, psi) [m, m, rad] in W, forgetting past frames."""
        self.pose = as_vector("pose", pose, 3).copy()
        # (q, dt) per frame, and C of the frames that end the window's intervals
        self._positions: deque[tuple[NDArray[np.float64], float]] = deque()
        self._jacobians: deque[NDArray[np.float64]] = deque()
        self._jacobian_sum = np.zeros((N_JOINTS, 3))
        self._span = 0.0  # [s] covered by the window
        # hysteresis (hold_time): joints held out of the subset, how long each has
        # agreed [s] and its angle discrepancy accumulated meanwhile [rad]
        self._held = np.zeros(N_JOINTS, dtype=bool)
        self._agreed = np.zeros(N_JOINTS)
        self._drift = np.zeros(N_JOINTS)
        # growth of the hold (hold_growth): per wheel, its hold in multiples of
        # hold_time and the time since its last release or shortening [s] (inf: none)
        self._hold_factor = np.ones(N_JOINTS // 2)
        self._clean = np.full(N_JOINTS // 2, np.inf)
        # joints of the wheels the caller distrusts (distrust): ranked as held ones
        self._distrusted = np.zeros(N_JOINTS, dtype=bool)

    def distrust(self, wheels: NDArray[np.bool_]) -> None:
        """From the next frame, rank subsets with a joint of ``wheels`` (4,) bool (caster
        order) after those without, as for a held joint (docs/estimator.md, eq. N8),
        until the next call: the controller's friction estimate singles out a wheel on
        ice (:meth:`~allocator.estimation.friction.FrictionEstimator.distrusted`)."""
        self._distrusted = np.repeat(np.asarray(wheels, dtype=bool), 2)

    @property
    def hold_factors(self) -> NDArray[np.float64]:
        """(4,) each wheel's current hold in multiples of :attr:`hold_time` [-] (eq. N6)."""
        return self._hold_factor.copy()

    def rate_noise(self, span: float) -> NDArray[np.float64]:
        """(8,) std [rad/s] of a joint rate from two position readings ``span`` [s] apart."""
        return self._noise(span)[0]

    def _noise(self, span: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Rate noise std (8,) and the row scale (8, 3) that weights C by it."""
        cached = self._noise_cache.get(span)
        if cached is None:
            noise = np.sqrt(2.0 * self._angle_noise**2 / span**2 + self.config.rate_noise_floor**2)
            cached = (noise, 1.0 / (noise[:, None] * self._to_scaled))
            if len(self._noise_cache) > 64:  # irregular dt: do not grow without bound
                self._noise_cache.clear()
            self._noise_cache[span] = cached
        return cached

    def _windowed(
        self, q: NDArray[np.float64], jac: NDArray[np.float64], qdot: NDArray[np.float64], dt: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """C averaged over the window, rates from the position difference across it,
        and its span [s]; the current frame's own values when the window is 1 or empty.

        The window holds ``window`` intervals, or (``window = None``) the fewest recent
        ones spanning at least :attr:`window_time` (at most :data:`MAX_WINDOW`); C is
        averaged over the frames that end them (over the last ``window`` frames held
        until the first interval has left)."""
        positions, jacobians = self._positions, self._jacobians
        window = self.config.window
        if window == 1:
            return jac, qdot, dt
        limit = MAX_WINDOW if window is None else window
        if len(jacobians) == limit:
            self._jacobian_sum -= jacobians.popleft()
        jacobians.append(jac)
        self._jacobian_sum += jac
        positions.append((q.copy(), dt))  # the caller may reuse its buffer
        if len(positions) < 2:
            return jac, qdot, dt
        self._span += dt
        while len(positions) > limit + 1 or (
            window is None
            and len(positions) > 2
            and self._span - positions[1][1] >= self._window_time
        ):
            positions.popleft()
            self._span -= positions[0][1]  # the interval that left the window
            while len(jacobians) > len(positions) - 1:
                self._jacobian_sum -= jacobians.popleft()
        span = round(self._span, 12)  # a stable key for the noise cache despite round-off
        change = wrap_angle(q - positions[0][0])  # < pi per window: rates < pi / span
        return self._jacobian_sum / len(jacobians), change / span, span

    def update(self, q: ArrayLike, qdot: ArrayLike, dt: float) -> Estimate:
        """Estimate from one encoder frame and advance the pose by ``dt``.

        Args:
            q: (8,) joint positions [rad] in joint order (steering angles used).
            qdot: (8,) measured joint rates [rad/s].
            dt: time since the previous update [s], in [1e-9, 3600] (``as_period``).
        """
        q = as_vector("q", q, N_JOINTS)
        qdot = as_vector("qdot", qdot, N_JOINTS)
        dt = as_period("dt", dt)
        return self.estimate(q, qdot, dt, integrate=True)

    def estimate(
        self, q: NDArray[np.float64], qdot: NDArray[np.float64], dt: float, integrate: bool = False
    ) -> Estimate:
        """:meth:`update` without input checks; the pose advances by ``dt`` only if
        ``integrate`` (the returned ``pose`` is the current one)."""
        cfg = self.config
        jac = self.vehicle.kinematics.jacobian(q[STEER])  # (8, 3)
        jac_window, rates_window, span = self._windowed(q, jac, qdot, dt)
        self.feedforward_rates = (rates_window if self.smooth_rates else qdot).copy()
        noise, scale = self._noise(span)
        rows = jac_window * scale  # noise-weighted rows in z
        rates = rates_window / noise  # noise-weighted rates
        # eq. (15) by cofactors: X_m = cof_m^T y_m / det_m, cof row k = row k+1 x row k+2;
        # one gather gives the cofactors' factors and the triples' own rows
        factors = np.take(rows, _TRIPLE_GATHER)  # (5, 504)
        cof = factors[0] * factors[1] - factors[2] * factors[3]  # (504,) = (56, 3, 3)
        products = (factors[4] * cof).reshape(-1, 9)
        det = products[:, 0] + products[:, 1] + products[:, 2]  # Laplace along row 0
        # skip near-singular triples: normalized volume |det| / prod ||row|| < min_volume
        row_norm2 = (factors[4] * factors[4]).reshape(-1, 3, 3).sum(axis=2).prod(axis=1)
        valid = det * det >= self._min_volume2 * row_norm2
        inv_det = valid / np.where(valid, det, 1.0)  # 0 for skipped triples
        moments = np.empty((len(TRIPLES), 6))  # per triple: 1, X, |X|^2, tr(cov)
        moments[:, 0] = valid
        twists = moments[:, 1:4]
        np.multiply(
            (np.take(rates, TRIPLES)[:, None, :] @ cof.reshape(-1, 3, 3))[:, 0],
            inv_det[:, None],
            out=twists,
        )
        moments[:, 4] = (twists * twists).sum(axis=1)
        moments[:, 5] = (cof * cof).reshape(-1, 9).sum(axis=1) * (inv_det * inv_det)
        sums = MEMBERSHIP @ moments  # (163, 6): eq. (17) per subset
        inv_count = 1.0 / np.maximum(sums[:, 0], 1.0)
        mean = sums[:, 1:4] * inv_count[:, None]
        variance = (sums[:, 4] - (mean * mean).sum(axis=1) * sums[:, 0]) * inv_count
        noise_var = sums[:, 5] * inv_count
        # the variance (eq. 17) that encoder noise alone gives: E[var_p] = mean_m
        # tr cov X_m - ||mean_m A_m||_F^2, A_m = dX_m/dy (8 columns), unit noise in y
        maps = np.zeros(len(TRIPLES) * 3 * N_JOINTS)
        maps[_SCATTER] = (cof.reshape(-1, 3, 3) * inv_det[:, None, None]).ravel()
        mean_map = MEMBERSHIP @ maps.reshape(len(TRIPLES), 3 * N_JOINTS)  # (163, 24) sums
        expected = noise_var - (mean_map * mean_map).sum(axis=1) * (inv_count * inv_count)
        usable = sums[:, 0] >= 2.0
        passed = usable & (variance <= self._consensus2 * expected)
        # Largest M that passes, then least variance (eq. 16); if none passes, the
        # least-variance usable subset of M = 4. rank in [0, 1) orders by variance.
        # Hysteresis: a subset with a held (or distrusted) joint ranks after every passing
        # subset without one (and a failing one after the failing ones without); only while
        # at most MAX_HELD joints are held and all the others pass the test together
        # (else the slips are spread over the wheels and the test alone decides).
        rank = variance / (np.abs(variance) + (float(noise_var[0]) + 1e-300))  # [0] is all 8
        tier = np.where(passed, self._tier_passed, _TIER_FAILED + 1e4 * ~usable)
        held = self._held | self._distrusted
        if 0 < held.sum() <= MAX_HELD and passed[_SUBSET_OF_BITS[int(_BITS @ ~held)]]:
            tier = tier + np.where(passed, 5.0, 1.0) * SUBSET_MASKS[:, held].any(axis=1)
        best = int((tier + rank).argmin())
        subset = SUBSET_MASKS[best]
        # eq. (18): weighted least squares on the subset, and on all 8 joints (naive),
        # from the current frame; and on the subset over the window, for the slip
        frame_noise, frame_scale = self._noise(dt)
        frame_rows = jac * frame_scale
        select = _SELECT[best]  # (2, 8)
        normal = np.einsum("kj,ja,jb->kab", select, frame_rows, frame_rows).reshape(2, 9)
        rhs = select @ (frame_rows * (qdot / frame_noise)[:, None])  # (2, 3)
        twist = self._solve(normal[0], rhs[0], frame_rows, qdot / frame_noise)
        twist_naive = self._solve(normal[1], rhs[1], frame_rows, qdot / frame_noise)
        if span == dt:  # no window: the slip is the current frame's
            jac_window, rates_window, twist_window = jac, qdot, twist
        else:
            chosen = rows[subset]
            twist_window = self._solve(
                (chosen.T @ chosen).ravel(), chosen.T @ rates[subset], rows, rates
            )
            # an encoder glitch: this frame's rates of the subset disagree with its
            # twist (a one-frame spike the windowed test cannot see): use the window's
            residual = np.abs(qdot - jac @ twist) / frame_noise
            if residual[subset].max() > cfg.spike_gate:
                twist = twist_window
        predicted = jac_window @ twist_window
        ratio = (rates_window - predicted) / np.maximum(np.abs(predicted), self._slip_floor)
        slip = np.minimum(np.maximum(ratio, -cfg.slip_max), cfg.slip_max)
        if self.hold_time > 0.0:
            self._hold(subset, rates_window - predicted, noise, dt, bool(passed[best]))
        if integrate:
            integrate_pose(self.pose, twist, dt)
        return Estimate(
            twist,
            twist_naive,
            self.pose.copy(),
            slip,
            subset,
            float(variance[best]),
            float(expected[best]),
            bool(passed[best]),
            jac @ twist,
            jac,
        )

    def _hold(
        self,
        subset: NDArray[np.bool_],
        excess: NDArray[np.float64],
        noise: NDArray[np.float64],
        dt: float,
        consensus: bool,
    ) -> None:
        """Hysteresis after the subset choice (docs/estimator.md, eq. N4). A joint left
        out of a subset that passed the test (``consensus``) with a windowed excess rate
        ``excess`` [rad/s] (against the subset's twist) beyond ``hold_gate`` times its
        rate noise ``noise`` [rad/s] is held; a held joint accumulates its excess over
        ``dt`` [s] into an angle discrepancy and restarts its agreement when that
        exceeds ``hold_gate`` times the discrepancy's noise; it is released after
        ``hold_time`` of agreement (times its wheel's hold factor, :meth:`_grow`), or
        when the subset takes it back."""
        held, agreed, drift = self._held, self._agreed, self._drift
        out = ~subset
        going = out & held  # held before this frame and still out
        drift[going] += excess[going] * dt
        agreed[going] += dt
        limit = self._hold_noise2 + (self.config.rate_noise_floor * agreed) ** 2
        broke = going & (drift * drift > self._hold_gate2 * limit)
        # each joint's hold: hold_time times its wheel's factor (1 without growth)
        hold_time = np.repeat(self.hold_time * self._hold_factor, 2)
        released = going & ~broke & (agreed >= hold_time)
        starts = out & ~held & (excess * excess > self._hold_gate2 * noise * noise)
        starts &= consensus  # against a subset that passed: a failed one may slip itself
        drift[broke | released | subset | starts] = 0.0
        agreed[broke | released | subset | starts] = 0.0
        before = np.any(held.reshape(-1, 2), axis=1)  # (4,) wheels held before this frame
        held[:] = (going & ~released) | starts
        if self._growth:
            self._grow(before, dt)

    def _grow(self, before: NDArray[np.bool_], dt: float) -> None:
        """The hold's growth per wheel (docs/estimator.md, eq. N6), after this frame's
        holds: ``before`` (4,) the wheels with a held joint before the frame. A wheel
        held again while its time since the last release is shorter than its hold
        (``hold_factor * hold_time``) has its factor multiplied by ``hold_growth`` (at
        most ``hold_cap``), if at most :data:`MAX_HELD` joints are held; a released
        wheel's clock restarts; each stretch of a hold's length without a hold divides
        the factor by ``hold_growth`` (at least 1)."""
        cfg, factor, clean = self.config, self._hold_factor, self._clean
        now = np.any(self._held.reshape(-1, 2), axis=1)
        length = self.hold_time * factor  # (4,) [s] each wheel's current hold
        again = now & ~before & (clean < length)
        if again.any() and self._held.sum() <= MAX_HELD:
            factor[again] = np.minimum(factor[again] * cfg.hold_growth, cfg.hold_cap)
        clean[before & ~now] = 0.0  # released: the clock restarts
        free = ~before & ~now
        clean[free] += dt
        shorter = free & (clean >= length) & (factor > 1.0)
        factor[shorter] = np.maximum(factor[shorter] / cfg.hold_growth, 1.0)
        clean[shorter] = 0.0

    def _solve(
        self,
        normal: NDArray[np.float64],
        rhs: NDArray[np.float64],
        rows: NDArray[np.float64],
        rates: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Twist from normal equations in z; lstsq on all rows if they are singular."""
        twist = solve3(normal, rhs)
        if twist is None:  # rank-deficient rows: a singular configuration
            twist = np.linalg.lstsq(rows, rates, rcond=None)[0].astype(np.float64, copy=False)
        return twist / self._to_scaled
