"""The ``oracle`` reference mode (simulation only): the qp mode's law and QP fed with
the plant's truth instead of the encoder-only estimate.

Each period the oracle takes from :meth:`pcv_sim.dart_plant.DartPlant.truth`, at the
encoder frame the controller is given:

* the pose X and body twist nu fed back to the law (eq. 21-22), in place of the
  estimator's (eq. 14-18);
* the true steering angles and joint rates, for C(phi), the friction feedforward
  M_f(qdot) and the slip ratios;
* the slip ratios of eq. (23) from the true rates, with the estimator's guard:
  ``s_j = (qdot_j - (C nu)_j) / max(|(C nu)_j|, floor_j)``, clipped to
  ``+-slip_max`` (the floors and clip of the experiment's ``[controller.estimator]``);
* the per-wheel friction mu_i in effect: the QP's pyramids are built on
  ``mu_nominal N_i``, so the oracle passes the normal loads ``N_i mu_i / mu_nominal``
  (the static share scaled), which makes them ``mu_i N_i``: the allocator is used
  unchanged and never sees the plant.

The QP is the qp mode's (the experiment's ``[controller.qp]`` and ``[controller.allocator]``)
but for ``mu_slip`` = :data:`ORACLE_MU_SLIP` = 1 (since issue 13's tuning also the qp
mode's default, which there acts on the online friction estimate). The former qp default
``mu_slip`` = 20 shrank a slipping wheel's pyramid to ``mu / (1 + 20 sigma)`` because its
mu was unknown; on the true mu that shrink counts the low friction twice and the cones
close (the oracle lost rotating-translation by 118-128 cm). Measured on the suite
(docs/experiments.md, "The oracle"), ``mu_slip`` 1 had the smallest geometric mean of
20, 0 and 1 and lost no scenario (at most 0.52 cm or 1.7x from the best of the three):
with 0 the pyramids allow a sliding wheel its whole kinetic mu_i N_i and it keeps sliding
(ice-strip-accel-turn 1.76 against 0.54 cm); a mild shrink, half the pyramid at
sigma = 1, gives it its grip back.

No encoder-only method has better information, so the oracle's error is the bound
each scenario's results are read against, never a product mode: ``pcv serve`` and
the wire do not accept it (docs/experiments.md, "The oracle").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from allocator.allocation import AllocationMode, Allocator
from allocator.control.controller import PeriodOutput
from allocator.control.law import ComputedTorqueLaw, Reference
from allocator.control.modes import CONTROLLER_MODES
from allocator.control.settings import ControllerSettings
from allocator.estimation.estimator import Estimate
from allocator.model.kinematics import ROLL, STEER
from allocator.model.vehicle import Vehicle
from pcv_sim.plant import PlantTruth

#: the oracle's mode name (``--modes ...,oracle``, an experiment's or campaign's ``modes``)
ORACLE = "oracle"
#: the modes a simulation runs: the controller's, then the oracle (the bound)
SIM_MODES = (*(str(mode) for mode in CONTROLLER_MODES), ORACLE)
#: the oracle's row in every table (``pcv compare``'s, a campaign report's): the bound
ORACLE_LABEL = "oracle (bound)"
#: the oracle's ``mu_slip``, the one qp weight it replaces (module doc): its pyramids carry
#: the true mu_i, so the qp mode's shrink with slip, a stand-in for the unknown mu, is cut
ORACLE_MU_SLIP = 1.0


class OracleController:
    """The qp mode's law and allocator on the plant's truth (module doc).

    Has :class:`~allocator.control.controller.Controller`'s ``step``, so an experiment
    runs it in the same loop; the encoder frame it is given is ignored.

    Args:
        vehicle: the vehicle description.
        settings: the experiment's controller settings (gains, allocator, solver,
            estimator floors, friction compensation), as the qp mode's.
        truth: returns the plant's truth at the frame being controlled
            (``plant.truth``).
        mu_slip: replaces the qp mode's ``mu_slip`` [-] (None: :data:`ORACLE_MU_SLIP`).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        settings: ControllerSettings,
        truth: Callable[[], PlantTruth],
        mu_slip: float | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.mode = ORACLE
        self._truth = truth
        self.law = ComputedTorqueLaw(vehicle, settings.gains, settings.friction_compensation)
        weights = dataclasses.replace(
            settings.allocator.weights, mu_slip=ORACLE_MU_SLIP if mu_slip is None else mu_slip
        )
        config = dataclasses.replace(settings.allocator, weights=weights)
        self.allocator = Allocator(vehicle, AllocationMode.QP, settings.solver, config)
        assert self.allocator.qp is not None  # the qp mode builds its problem
        self._mu_nominal = float(self.allocator.qp.mu)
        estimator = settings.estimator
        self._slip_floor = np.empty(8)
        self._slip_floor[ROLL] = estimator.roll_slip_floor
        self._slip_floor[STEER] = estimator.steer_slip_floor
        self._slip_max = estimator.slip_max
        self._all_joints = np.ones(8, dtype=bool)

    def reset(self, pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Forget the allocator's memory (the pose is the plant's, not integrated)."""
        self.allocator.reset()

    def step(self, q: ArrayLike, qdot: ArrayLike, dt: float, reference: Reference) -> PeriodOutput:
        """Torques for the current period, from the truth (``q``, ``qdot``, ``dt`` unused).

        ``estimate`` of the output holds the truth: twist (also as ``twist_naive``),
        pose, the true slip ratios, all 8 joints as the subset, zero variance.
        """
        truth = self._truth()
        pose = truth.pose.copy()
        twist = truth.twist.copy()
        rates = truth.joint_rates
        steer = truth.joint_positions[STEER]
        jac = self.vehicle.kinematics.jacobian(steer)
        predicted = jac @ twist
        ratio = (rates - predicted) / np.maximum(np.abs(predicted), self._slip_floor)
        slip = np.clip(ratio, -self._slip_max, self._slip_max)
        load = self.vehicle.normal_load_static * (truth.mu / self._mu_nominal)
        control = self.law._compute(reference, pose, twist, steer, rates)
        allocation = self.allocator._allocate(
            control.wrench, steer, slip, load, jac, control.feedforward
        )
        estimate = Estimate(
            twist, twist, pose, slip, self._all_joints.copy(), 0.0, 0.0, True, predicted, jac
        )
        return PeriodOutput(allocation.torques, pose, twist, estimate, control, allocation)
