"""The allocation QP: decision ``tau`` (8,) [N m].

.. math::

    \\min_\\tau \\; & (C^T\\tau - F)^T W (C^T\\tau - F)
        + \\sum_j w_j(s)\\, \\tau_j^2 + \\rho \\|\\tau - \\tau_{prev}\\|^2
        + \\rho_r \\|\\tau - K_1 S\\|^2 \\\\
    \\text{s.t.} \\; & n_k^T f_i \\le \\mu_i(s) N_i \\cos(\\pi / n_f)
        \\quad k = 1..n_f, \\; i = 1..4 \\quad \\text{(friction pyramid)} \\\\
    & |\\tau_j + \\tau_{ff,j}| \\le \\tau_{max,j} \\quad \\text{(motor limits)} \\\\
    & C^T \\tau = F \\quad \\text{(instead of the tracking cost, if hard)}

``tau`` is the part of the motor torque that reaches the ground; the feedforward
``tau_ff`` (drive-train friction compensation, ``M_f`` of eq. 8) is added after
the solve. The contact force of caster i follows eq. (8) quasi-statically:
``f_i = J_h^{-T} T_i = (tau_roll_i / r, tau_steer_i / b)`` (longitudinal, lateral in
the caster frame). The pyramid is inscribed in the cone (faces at ``pi/n_f`` offsets),
so it never allows more than ``mu N``. Slip raises the wheel's effort weight,
``w_j = w_0 (1 + k_w sigma_i)``, and lowers its friction,
``mu_i = mu / (1 + k_mu sigma_i)``, with ``sigma_i = hypot(s_roll_i, s_steer_i)``.

``W = w_t diag(1, 1, 1 / L^2)`` compares the yaw moment with forces through L = h.

The null-space reference ``rho_r ||tau - tau_ref||^2``, ``tau_ref = K_1 S`` with
``K_1 = -diag(k)`` the null-space gain of eq. (24-25), makes the paper's law a mode of
this QP: with the hard equality, no other cost and no inequalities, the minimizer of
``||tau - tau_ref||^2`` on ``C^T tau = F`` is ``(C^T)^+ F + N K_1 S`` exactly
(:data:`PAPER_LAW`; the closed form's step limit is not part of it).
The QP is returned as a value (:class:`QpProblem`) in the ``1/2 x'Px + q'x`` form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from allocator.errors import InputError, shown
from allocator.model.kinematics import CASTER_OF_JOINT, N_CASTERS, N_JOINTS, ROLL, STEER
from allocator.model.vehicle import Vehicle
from allocator.validation import as_flag, as_nonnegative, as_positive, check_at_most


class QpProblem(NamedTuple):
    """``min 1/2 x'Px + q'x  s.t.  G x <= h,  A x = b,  lb <= x <= ub``.

    ``G``/``h`` and ``A``/``b`` may have zero rows. Shapes: P (n, n), q (n,),
    G (m, n), h (m,), A (k, n), b (k,), lb and ub (n,).
    """

    P: NDArray[np.float64]
    q: NDArray[np.float64]
    G: NDArray[np.float64]
    h: NDArray[np.float64]
    A: NDArray[np.float64]
    b: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]

    def violation(self, x: NDArray[np.float64]) -> float:
        """Worst constraint violation of ``x`` (>= 0)."""
        worst = max(0.0, (x - self.ub).max(), (self.lb - x).max())
        if len(self.h):
            worst = max(worst, (self.G @ x - self.h).max())
        if len(self.b):
            worst = max(worst, np.abs(self.A @ x - self.b).max())
        return float(worst)

    def objective(self, x: NDArray[np.float64]) -> float:
        return float(0.5 * x @ self.P @ x + self.q @ x)


#: upper ends of the QP weights (:class:`QpWeights`), in their units
WEIGHT_RANGES = {
    "tracking": 1e6,
    "effort": 1e6,
    "slip": 1e4,
    "smoothing": 1e6,
    "mu_slip": 100.0,
    "null_space_reference": 1e6,
}


@dataclass(frozen=True)
class QpWeights:
    """Weights and constraint options of the allocation QP.

    Ranges (issue 14; from a file, in code): ``tracking`` and ``effort`` in (0, 1e6],
    ``slip`` in [0, 1e4], ``smoothing`` and ``null_space_reference`` in [0, 1e6],
    ``mu_slip`` in [0, 100] (:data:`WEIGHT_RANGES`), ``slip_memory`` in [0, 1): beyond
    them the QP's cost spans more than 12 orders of magnitude and the solvers lose
    their accuracy. ``effort`` may be 0 if ``null_space_reference`` > 0 (the cost stays
    strictly convex), as in :data:`PAPER_LAW`.

    Attributes:
        tracking: w_t [1/N^2]; None makes ``C^T tau = F`` a hard equality.
        effort: w_0, base weight of each ``tau_j^2`` [1/(N m)^2].
        slip: k_w, growth of a wheel's effort weight per unit slip [-].
        smoothing: rho, weight of ``||tau - tau_prev||^2`` [1/(N m)^2].
        friction_faces: faces n_f of each friction pyramid (0 disables the cones).
        mu_slip: k_mu, friction reduction per unit slip [-].
        torque_limits: bound ``|tau_j| <= tau_max_j``.
        slip_memory: per-call retention r of each wheel's slip magnitude,
            ``sigma_i <- max(sigma_now, r sigma_i)`` in [0, 1): a wheel that slipped
            stays unloaded while its slip decays (0.99 ~ 0.1 s at 1 kHz); 0: none.
        null_space_reference: rho_r, weight of ``||tau - K_1 S||^2`` [1/(N m)^2], the
            pull toward the paper's null-space torques (eq. 24-25; ``K_1`` from the
            allocator's ``null_space_gain``); 0: off.
    """

    tracking: float | None = 100.0
    effort: float = 1.0
    slip: float = 20.0
    smoothing: float = 0.01
    friction_faces: int = 8
    mu_slip: float = 1.0
    torque_limits: bool = True
    slip_memory: float = 0.99
    null_space_reference: float = 0.3

    def __post_init__(self) -> None:
        if self.tracking is not None:
            check_at_most(
                "tracking", as_positive("tracking", self.tracking), WEIGHT_RANGES["tracking"]
            )
        reference = as_nonnegative("null_space_reference", self.null_space_reference)
        effort = (as_nonnegative if reference else as_positive)("effort", self.effort)
        check_at_most("effort", effort, WEIGHT_RANGES["effort"])
        for name in ("slip", "smoothing", "mu_slip", "slip_memory", "null_space_reference"):
            value = as_nonnegative(name, getattr(self, name))
            if name in WEIGHT_RANGES:
                check_at_most(name, value, WEIGHT_RANGES[name])
        if self.slip_memory >= 1.0:
            raise InputError("slip_memory", f"must be < 1. Got: {shown(self.slip_memory)}")
        if type(self.friction_faces) is not int or self.friction_faces not in (0, 4, 8, 16):
            raise InputError(
                "friction_faces", f"must be 0, 4, 8 or 16. Got: {shown(self.friction_faces)}"
            )
        as_flag("torque_limits", self.torque_limits)


#: The paper's law (eq. 19, 24, 25) as a parameter set of the QP: hard equality, the
#: null-space reference alone, no inequalities. Its solution is ``(C^T)^+ F + N K_1 S``
#: (the closed form without its step limit and saturation).
PAPER_LAW = QpWeights(
    tracking=None,
    effort=0.0,
    slip=0.0,
    smoothing=0.0,
    friction_faces=0,
    mu_slip=0.0,
    torque_limits=False,
    slip_memory=0.0,
    null_space_reference=1.0,
)

#: [1/(N m)^2] rho_r of the ``qp_reference`` parameter set
REFERENCE_WEIGHT = 1.0

#: The allocation modes as named parameter sets of the one QP (docs/allocation.md):
#: ``pinv`` the paper's law (the pinv mode runs its closed form, the fast path),
#: ``qp`` the default weights (docs/allocation.md, "Why these defaults"),
#: ``qp_reference`` those with the null-space reference raised to :data:`REFERENCE_WEIGHT`.
PARAMETER_SETS = {
    "pinv": PAPER_LAW,
    "qp": QpWeights(),
    "qp_reference": QpWeights(null_space_reference=REFERENCE_WEIGHT),
}


class AllocationQp:
    """Builds the allocation QP for one vehicle; the fixed parts are computed once.

    Args:
        vehicle: the vehicle description.
        weights: cost weights and constraint options.
        mu: nominal friction coefficient [-]; None -> ``vehicle.mu``.
        null_space_gain: (k_roll, k_steer) of ``K_1 = -diag(k)`` [N m per unit slip]
            for the null-space reference (the allocator's ``null_space_gain``).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        weights: QpWeights,
        mu: float | None = None,
        null_space_gain: tuple[float, float] = (1.0, 0.1),
    ):
        self.vehicle = vehicle
        self.weights = weights
        self.mu = vehicle.mu if mu is None else mu
        self._reference_gain = np.empty(N_JOINTS)  # rho_r k per joint
        self._reference_gain[ROLL], self._reference_gain[STEER] = null_space_gain
        self._reference_gain *= weights.null_space_reference
        length = vehicle.caster_distance
        self._tracking = (
            None
            if weights.tracking is None
            else weights.tracking * np.array([1.0, 1.0, 1.0 / length**2])
        )
        self.limits = vehicle.torque_max
        faces = weights.friction_faces
        if faces:
            angle = 2.0 * np.pi * np.arange(faces) / faces + np.pi / faces
            normals = np.stack([np.cos(angle), np.sin(angle)], axis=1)  # (n_f, 2)
            G = np.zeros((N_CASTERS * faces, N_JOINTS))
            for i in range(N_CASTERS):
                G[i * faces : (i + 1) * faces, 2 * i] = normals[:, 0] / vehicle.wheel_radius
                G[i * faces : (i + 1) * faces, 2 * i + 1] = normals[:, 1] / vehicle.caster_offset
            self._cone_scale = np.cos(np.pi / faces)
        else:
            G = np.zeros((0, N_JOINTS))
            self._cone_scale = 1.0
        self.G = G
        self._faces = faces
        self._face_wheel = np.repeat(np.arange(N_CASTERS), faces)  # (4 n_f,) wheel of each face
        self._no_rows = np.zeros(0)
        self._no_equality = np.zeros((0, N_JOINTS))
        self._upper = self.limits if weights.torque_limits else np.full(N_JOINTS, np.inf)
        self._sigma = np.zeros(N_CASTERS)  # remembered wheel slip (slip_memory)
        self._lower = -self._upper

    def reset(self) -> None:
        """Forget the remembered wheel slip (``slip_memory``)."""
        self._sigma = np.zeros(N_CASTERS)

    def wheel_slip(self, slip: NDArray[np.float64]) -> NDArray[np.float64]:
        """(4,) slip magnitude sigma_i of each wheel from the 8 joint slip ratios."""
        return np.hypot(slip[ROLL], slip[STEER])

    def build(
        self,
        jac: NDArray[np.float64],
        wrench: NDArray[np.float64],
        slip: NDArray[np.float64],
        normal_load: NDArray[np.float64],
        torque_prev: NDArray[np.float64],
        feedforward: NDArray[np.float64] | None = None,
    ) -> QpProblem:
        """The QP for one period.

        Args:
            jac: C (8, 3) at the current steering angles.
            wrench: F (3,) desired body wrench [N, N, N m].
            slip: (8,) joint slip ratios [-].
            normal_load: (4,) wheel normal loads N_i [N].
            torque_prev: (8,) previous allocated torques [N m] for the smoothing term.
                (The null-space reference ``tau_ref = K_1 S`` comes from ``slip``.)
            feedforward: (8,) torques [N m] added to the allocated ones after the
                solve (drive-train friction compensation); the motor limits apply
                to the sum, so the bounds on tau shift by it.
        """
        w = self.weights
        sigma = self.wheel_slip(slip)
        if w.slip_memory:
            sigma = self._sigma = np.maximum(sigma, w.slip_memory * self._sigma)
        effort = 2.0 * (w.effort * (1.0 + w.slip * sigma)[CASTER_OF_JOINT] + w.smoothing)
        pull = w.smoothing * torque_prev  # the linear part of the quadratic pulls
        if w.null_space_reference:  # rho_r ||tau - K_1 S||^2, K_1 = -diag(k)
            effort = effort + 2.0 * w.null_space_reference
            pull = pull - self._reference_gain * slip
        if self._tracking is None:
            P = np.diag(effort)
            q = -2.0 * pull
            A, b = jac.T.copy(), wrench.copy()
        else:
            weighted = jac * self._tracking  # C W, (8, 3)
            P = 2.0 * (weighted @ jac.T)
            P.ravel()[:: N_JOINTS + 1] += effort  # the diagonal
            q = -2.0 * (weighted @ wrench + pull)
            A, b = self._no_equality, self._no_rows
        if self._faces:
            h = ((self.mu * self._cone_scale) * normal_load / (1.0 + w.mu_slip * sigma))[
                self._face_wheel
            ]
        else:
            h = self._no_rows
        if feedforward is None:
            return QpProblem(P, q, self.G, h, A, b, self._lower, self._upper)
        return QpProblem(
            P, q, self.G, h, A, b, self._lower - feedforward, self._upper - feedforward
        )
