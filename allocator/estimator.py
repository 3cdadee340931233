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
  least-variance subset of M = 4 is used and ``consensus`` is False.
* **Slip-ratio guard.** ``s_j = (qdot_meas - qdot_pred) / max(|qdot_pred|, floor_j)``,
  clipped to ``[-slip_max, slip_max]``: the paper's eq. (23) where the predicted
  rate is large, a scaled rate error where it is near zero (steering joints). The
  sign is that of the excess rate, so a wheel spun up by a positive torque has a
  positive slip whichever way the vehicle moves (see the allocation's K_1 sign).
* **Pose** is the integral of the estimated twist (midpoint heading).

Everything per update is a handful of vectorized numpy calls over index tables
precomputed once (56 triples, 163 subsets, a 163x56 membership matrix).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .errors import InputError
from .kinematics import N_JOINTS, ROLL, STEER
from .linalg import solve3
from .odometry import integrate_pose
from .validation import as_positive, as_vector
from .vehicle import Vehicle

TRIPLES = np.array(list(itertools.combinations(range(N_JOINTS), 3)))  # (56, 3)
SUBSETS = [s for m in range(N_JOINTS, 3, -1) for s in itertools.combinations(range(N_JOINTS), m)]
SUBSET_MASKS = np.zeros((len(SUBSETS), N_JOINTS), dtype=bool)  # (163, 8), largest M first
for _p, _s in enumerate(SUBSETS):
    SUBSET_MASKS[_p, list(_s)] = True
SUBSET_SIZES = SUBSET_MASKS.sum(axis=1)  # (163,)
# MEMBERSHIP[p, m]: triple m lies inside subset p
MEMBERSHIP = SUBSET_MASKS[:, TRIPLES].all(axis=2).astype(float)  # (163, 56)


def _cofactor_gathers() -> np.ndarray:
    """Flat indices into a (8, 3) row array giving, per triple, the four factors of
    its cofactor rows: row k of the cofactor matrix is row (k+1) x row (k+2)."""
    nxt1, nxt2 = TRIPLES[:, [1, 2, 0]], TRIPLES[:, [2, 0, 1]]  # (56, 3) row indices
    col1, col2 = np.array([1, 2, 0]), np.array([2, 0, 1])     # cross-product columns
    flat = [3 * nxt1[:, :, None] + col1, 3 * nxt2[:, :, None] + col2,
            3 * nxt1[:, :, None] + col2, 3 * nxt2[:, :, None] + col1]
    return np.stack(flat).reshape(4, -1)  # (4, 504)


_COFACTOR_INDEX = _cofactor_gathers()
_FIRST_ROW_INDEX = (3 * TRIPLES[:, :1] + np.arange(3)).ravel()  # (168,) triple's first row
# subset choice: passing subsets rank by decreasing M, failing ones after them (M = 4 first)
_TIER_PASSED = (N_JOINTS - SUBSET_SIZES).astype(float)
_TIER_FAILED = np.where(SUBSET_SIZES == 4, 10.0, 100.0)
# _SELECT[p] = [mask of subset p; all joints], to sum least-squares terms in one matmul
_SELECT = np.stack([SUBSET_MASKS, np.ones_like(SUBSET_MASKS)], axis=1).astype(float)  # (163, 2, 8)


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of :class:`SlipEstimator` (units in brackets).

    Attributes:
        length_scale: L [m] weighting yaw rate against speed; None -> caster distance h.
        min_volume: normalized volume below which a triple is skipped [-], in (0, 1).
        consensus_factor: k of the consensus test ``var <= k^2 noise`` [-].
        roll_rate_noise: encoder rate noise std of rolling joints [rad/s];
            None -> quantization of ``counts_per_rev`` over the update's dt.
        steer_rate_noise: same for steering joints [rad/s].
        rate_noise_floor: added in quadrature to the noise std [rad/s].
        roll_slip_floor: slip-ratio denominator floor of rolling joints [rad/s].
        steer_slip_floor: same for steering joints [rad/s].
        slip_max: slip ratios are clipped to +-slip_max [-].
    """

    length_scale: float | None = None
    min_volume: float = 0.05
    consensus_factor: float = 3.0
    roll_rate_noise: float | None = None
    steer_rate_noise: float | None = None
    rate_noise_floor: float = 1e-3
    roll_slip_floor: float = 0.5
    steer_slip_floor: float = 0.5
    slip_max: float = 10.0

    def __post_init__(self):
        for name in ("min_volume", "consensus_factor", "rate_noise_floor", "roll_slip_floor",
                     "steer_slip_floor", "slip_max"):
            as_positive(name, getattr(self, name))
        for name in ("length_scale", "roll_rate_noise", "steer_rate_noise"):
            if getattr(self, name) is not None:
                as_positive(name, getattr(self, name))
        if self.min_volume >= 1.0:
            raise InputError("min_volume", f"must be < 1. Got: {self.min_volume}")


class Estimate(NamedTuple):
    """One estimator update. Frames: body L for twists, world W for the pose.

    Attributes:
        twist: (3,) body twist (vx, vy, wz) [m/s, m/s, rad/s] from the chosen subset (eq. 18).
        twist_naive: (3,) least squares over all 8 joints (the classic odometry).
        pose: (3,) integrated pose (x, y, psi) [m, m, rad] in W.
        slip: (8,) slip ratio per joint [-] (see module doc for the guard).
        subset: (8,) bool, joints used for ``twist``.
        variance: triple variance of the chosen subset [(m/s)^2] (eq. 17).
        noise_variance: the encoder noise's share of that variance [(m/s)^2].
        consensus: True if the chosen subset passed the consensus test.
        joint_rate_pred: (8,) joint rates predicted from ``twist`` [rad/s].
        jacobian: C (8, 3) at the frame's steering angles.
    """

    twist: np.ndarray
    twist_naive: np.ndarray
    pose: np.ndarray
    slip: np.ndarray
    subset: np.ndarray
    variance: float
    noise_variance: float
    consensus: bool
    joint_rate_pred: np.ndarray
    jacobian: np.ndarray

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

    def __init__(self, vehicle: Vehicle, config: EstimatorConfig | None = None, pose=(0.0, 0.0, 0.0)):
        self.vehicle = vehicle
        self.config = config or EstimatorConfig()
        length = self.config.length_scale or vehicle.caster_distance
        self._to_scaled = np.array([1.0, 1.0, length])  # nu -> z
        self._slip_floor = np.empty(N_JOINTS)
        self._slip_floor[ROLL] = self.config.roll_slip_floor
        self._slip_floor[STEER] = self.config.steer_slip_floor
        self._noise_dt = None
        self._noise = None
        self.reset(pose)

    def reset(self, pose=(0.0, 0.0, 0.0)) -> None:
        """Restart the pose integration at ``pose`` (x, y, psi) [m, m, rad] in W."""
        self.pose = as_vector("pose", pose, 3).copy()

    def rate_noise(self, dt: float) -> np.ndarray:
        """(8,) encoder rate noise std [rad/s] assumed for an update over ``dt`` [s]."""
        if dt != self._noise_dt:
            self._set_noise(dt)
        return self._noise

    def _set_noise(self, dt: float) -> None:
        cfg = self.config
        # rate from count differences: two uniform quantization errors over dt
        quantization = 2.0 * np.pi / self.vehicle.counts_per_rev / (dt * np.sqrt(6.0))
        noise = np.empty(N_JOINTS)
        noise[ROLL] = quantization if cfg.roll_rate_noise is None else cfg.roll_rate_noise
        noise[STEER] = quantization if cfg.steer_rate_noise is None else cfg.steer_rate_noise
        self._noise = np.sqrt(noise**2 + cfg.rate_noise_floor**2)
        self._noise_dt = dt
        self._row_scale = 1.0 / (self._noise[:, None] * self._to_scaled)  # (8, 3)

    def update(self, q, qdot, dt) -> Estimate:
        """Estimate from one encoder frame and advance the pose by ``dt``.

        Args:
            q: (8,) joint positions [rad] in joint order (steering angles used).
            qdot: (8,) measured joint rates [rad/s].
            dt: time since the previous update [s], > 0.
        """
        q = as_vector("q", q, N_JOINTS)
        qdot = as_vector("qdot", qdot, N_JOINTS)
        dt = as_positive("dt", dt)
        return self.estimate(q[STEER], qdot, dt, integrate=True)

    def estimate(self, steer: np.ndarray, qdot: np.ndarray, dt: float,
                 integrate: bool = False) -> Estimate:
        """The twist and slip of one frame (unchecked inputs). The pose advances by
        ``dt`` only if ``integrate``; the returned ``pose`` is the current one."""
        cfg = self.config
        noise = self.rate_noise(dt)
        jac = self.vehicle.kinematics.jacobian(steer)        # (8, 3)
        rows = jac * self._row_scale                          # noise-weighted rows in z
        rates = qdot / noise                                  # noise-weighted rates
        # eq. (15) by cofactors: X_m = cof_m^T y_m / det_m, cof row k = row k+1 x row k+2
        factors = np.take(rows, _COFACTOR_INDEX)              # (4, 504)
        cof = (factors[0] * factors[1] - factors[2] * factors[3]).reshape(-1, 3, 3)
        first = np.take(rows, _FIRST_ROW_INDEX).reshape(-1, 1, 3)
        det = (first @ cof[:, 0, :, None]).ravel()            # (56,)
        # skip near-singular triples: normalized volume |det| / prod ||row|| < min_volume
        row_norm2 = (rows * rows).sum(axis=1)
        valid = det * det >= cfg.min_volume**2 * np.take(row_norm2, TRIPLES).prod(axis=1)
        inv_det = valid / np.where(valid, det, 1.0)
        moments = np.empty((len(TRIPLES), 6))                 # per triple: 1, X, |X|^2, tr(cov)
        moments[:, 0] = valid
        twists = (np.take(rates, TRIPLES)[:, None, :] @ cof)[:, 0] * inv_det[:, None]
        moments[:, 1:4] = twists
        moments[:, 4] = (twists * twists).sum(axis=1)
        moments[:, 5] = (cof * cof).sum(axis=(1, 2)) * (inv_det * inv_det)
        sums = MEMBERSHIP @ moments                            # (163, 6): eq. (17) per subset
        count = np.maximum(sums[:, 0], 1.0)
        mean = sums[:, 1:4] / count[:, None]
        variance = np.maximum(sums[:, 4] / count - (mean * mean).sum(axis=1), 0.0)
        noise_var = sums[:, 5] / count
        usable = sums[:, 0] >= 2.0
        passed = usable & (variance <= cfg.consensus_factor**2 * noise_var)
        # Largest M that passes, then least variance (eq. 16); if none passes, the
        # least-variance usable subset of M = 4. rank in [0, 1) orders by variance.
        rank = variance / (variance + noise_var.mean() + 1e-300)
        best = int((np.where(passed, _TIER_PASSED, np.where(usable, _TIER_FAILED, 1e4)) + rank).argmin())
        subset = SUBSET_MASKS[best]
        # eq. (18): weighted least squares on the subset, and on all 8 joints (naive)
        select = _SELECT[best]                                  # (2, 8)
        normal = np.einsum("kj,ja,jb->kab", select, rows, rows).reshape(2, 9)
        rhs = select @ (rows * rates[:, None])                  # (2, 3)
        twist, twist_naive = solve3(normal[0], rhs[0]), solve3(normal[1], rhs[1])
        if twist is None or twist_naive is None:  # rank-deficient rows: singular configuration
            fallback = np.linalg.lstsq(rows, rates, rcond=None)[0]
            twist = fallback if twist is None else twist
            twist_naive = fallback if twist_naive is None else twist_naive
        twist = twist / self._to_scaled
        twist_naive = twist_naive / self._to_scaled
        predicted = jac @ twist
        ratio = (qdot - predicted) / np.maximum(np.abs(predicted), self._slip_floor)
        slip = np.minimum(np.maximum(ratio, -cfg.slip_max), cfg.slip_max)
        if integrate:
            integrate_pose(self.pose, twist, dt)
        return Estimate(twist, twist_naive, self.pose.copy(), slip, subset, float(variance[best]),
                        float(noise_var[best]), bool(passed[best]), predicted, jac)
