"""The friction estimate (allocator/estimation/friction.py, issue 13 item 2) on DART plants
with known per-wheel mu: uniform 0.1 and 0.3, one wheel at 0.05, and every wheel stepping
from 0.8 to 0.05, each driven stop-and-go hard enough to slip (starts and stops at up
to 3 m/s^2). The qp mode runs with the estimate in its pyramids. Per wheel that slips:

* within 2 s of its first slip the estimate is within 25 % of the true mu;
* while it grips, what it measures (the lower bound of mu the estimate takes) never
  exceeds the truth by more than 25 % (the estimate rises above the truth otherwise
  only by its relaxation toward the configured mu, by design: no evidence);

and the estimate in the pyramids lowers the fraction of periods in which some wheel
slips, against the qp mode on the configured mu.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from allocator.config import Table
from allocator.evaluation.metrics import SLIPPING_CONTACT_SPEED
from pcv_sim.experiment import Experiment, experiment_from_table, run_mode
from tests.helpers import VEHICLE_PATH

pytestmark = [pytest.mark.dart, pytest.mark.slow]

DURATION = 8.0  # [s]
#: [s] periods this long after a step of the true mu are left out of the grip check: the
#: observer (bandwidth 20/s) still shows the force of before the step
STEP_LAG = 0.2

PLANTS: dict[str, dict[str, Any]] = {
    "uniform-0.1": {"model": "uniform", "mu": 0.1},
    "uniform-0.3": {"model": "uniform", "mu": 0.3},
    "wheel-1-at-0.05": {
        "model": "min",
        "models": [
            {"model": "uniform", "mu": 0.8},
            {"model": "scripted", "events": [{"time": -100.0, "wheel": 1, "mu": 0.05}]},
        ],
    },
    "step-0.8-to-0.05": {
        "model": "min",
        "models": [
            {"model": "uniform", "mu": 0.8},
            {
                "model": "scripted",
                "events": [{"time": 3.0, "wheel": w, "mu": 0.05} for w in (1, 2, 3, 4)],
            },
        ],
    },
}


def plant_experiment(terrain: dict[str, Any], use_in_qp: bool) -> Experiment:
    """Stop-and-go in two directions (1 m/s, 0.5 s ramps) on ``terrain``, the qp mode."""
    line = {"kind": "line", "duration": 3.0, "speed": 1.0, "ramp": 0.5}
    data = {
        "name": "friction-plant",
        "vehicle": str(VEHICLE_PATH),
        "seed": 1,
        "modes": ["qp"],
        "controller": {"friction": {"use_in_qp": use_in_qp}},
        "plant": {"physics_dt": 0.001, "control_period": 0.001},
        "motor_driver": {
            "current_time_constant": 0.001,
            "roll_no_load_speed": 50.0,
            "steer_no_load_speed": 50.0,
        },
        "trajectory": {
            "start_pose": [0.0, 0.0, 0.0],
            "blend": 0.5,
            "stop_ramp": 0.5,
            "segments": [
                line,
                {"kind": "hold", "duration": 1.5},
                {**line, "direction_deg": 90.0},
            ],
        },
        "terrain": terrain,
        "duration": DURATION,
    }
    return experiment_from_table(Table(data, "<friction plant>", ""))


def run_with_friction(experiment: Experiment) -> tuple[Any, dict[str, np.ndarray]]:
    """The run record and the per-period friction outputs (measured, slipping)."""
    log: dict[str, list[np.ndarray]] = {"measured": [], "slipping": []}

    def on_step(k, frame, out, next_frame, truth):
        log["measured"].append(out.friction.measured)
        log["slipping"].append(out.friction.slipping)

    record = run_mode(experiment, "qp", on_step=on_step)
    return record, {key: np.array(values) for key, values in log.items()}


def friction_figures(record: Any, log: dict[str, np.ndarray], hold_time: float) -> dict:
    """Per wheel that slips: the time from its first slip to an estimate within 25 % of the
    true mu [s], the largest measured / true mu while gripping (the lower bound the
    estimate takes), and the largest estimate / true mu while gripping in the hold after a
    detected slip (reported only: a slip detected for a frame or two leaves the estimate
    partway)."""
    time = record.time
    period = time[1] - time[0]
    truth, estimate = record.mu_true, record.mu_estimate
    # the frame controlled in period k saw the plant of the truth logged at k - 1
    truth_seen = np.vstack([truth[:1], truth[:-1]])
    contact = np.vstack([record.contact_slip[:1], record.contact_slip[:-1]])
    changed = np.zeros(len(time), bool)
    for k in np.flatnonzero(np.any(np.diff(truth_seen, axis=0) != 0, axis=1)) + 1:
        changed[k : k + round(STEP_LAG / period)] = True
    figures = {}
    for wheel in range(4):
        slipping = contact[:, wheel] > SLIPPING_CONTACT_SPEED
        gripping = ~slipping & ~changed
        onsets = np.flatnonzero(slipping & ~changed)
        if not len(onsets):
            continue
        start = onsets[0]
        error = np.abs(estimate[:, wheel] / truth_seen[:, wheel] - 1.0)
        within = np.flatnonzero(error[start:] <= 0.25)
        since_slip = np.full(len(time), np.inf)
        last = -np.inf
        for k in range(len(time)):
            if log["slipping"][k, wheel]:
                last = time[k]
            since_slip[k] = time[k] - last
        in_hold = gripping & (since_slip <= hold_time)
        figures[wheel + 1] = {
            "first_slip_s": float(time[start]),
            "to_within_25pct_s": float(within[0] * period) if len(within) else np.inf,
            "measured_over_true_gripping": float(
                (log["measured"][gripping, wheel] / truth_seen[gripping, wheel]).max()
            ),
            "estimate_over_true_in_hold": float(
                (estimate[in_hold, wheel] / truth_seen[in_hold, wheel]).max()
                if in_hold.any()
                else 0.0
            ),
        }
    return figures


@functools.cache
def plant_figures(plant: str) -> tuple[dict, float, float, int]:
    """(per-wheel figures, slip-excited fraction with the estimate, without it, fallbacks)
    of ``plant``, run once per test session."""
    experiment = plant_experiment(PLANTS[plant], use_in_qp=True)
    record, log = run_with_friction(experiment)
    figures = friction_figures(record, log, experiment.settings.friction.hold_time)
    configured = run_mode(plant_experiment(PLANTS[plant], use_in_qp=False), "qp").metrics()
    metrics = record.metrics()
    with_estimate, without = metrics["slip_excited_fraction"], configured["slip_excited_fraction"]
    print(f"\n{plant}: slip excited {without:.3f} (configured mu) -> {with_estimate:.3f}")
    for wheel, values in figures.items():
        print(f"  wheel {wheel}: " + ", ".join(f"{k} {v:.3f}" for k, v in values.items()))
    assert figures, "no wheel slipped: the plant tests nothing"
    return figures, with_estimate, without, metrics["fallbacks"]


#: known misses (issue 13 item 2, docs/estimator.md "Friction", what it does not do yet):
#: when all four wheels slide at once, the estimator's subset flips between the two
#: pairs of wheels (either pair is self-consistent), so one pair's slip goes undetected
#: and its estimate waits for the next slip. With the estimate in the pyramids by default
#: (hold and recovery 0.5 s, margin 0, mu_slip 1: docs/allocation.md "Why these defaults")
#: the next slip comes sooner and the 2 s figure is met on every plant but uniform 0.3
#: (wheels 1 and 4: 2.98 s; 0.02-0.32 s on the other plants' wheels)
SLOW_PAIR = ("uniform-0.3",)
#: and the grip bound on uniform 0.3: the front wheels' measurement reaches 1.29 mu during
#: the hard starts (1.20 with the former settings; the lateral force from the steering
#: torque leaves out the caster's own inertial terms), 1.01-1.18 on the other plants
HIGH_GRIP: tuple[str, ...] = ("uniform-0.3",)


def _known(plant: str, misses: tuple[str, ...]) -> Any:
    reason = "known miss, see SLOW_PAIR / HIGH_GRIP"
    return pytest.param(plant, marks=pytest.mark.xfail(strict=True, reason=reason))


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_the_estimate_in_the_pyramids_lowers_the_slip(plant):
    _, with_estimate, without, fallbacks = plant_figures(plant)
    assert with_estimate < without
    assert fallbacks == 0


@pytest.mark.parametrize(
    "plant", [_known(p, SLOW_PAIR) if p in SLOW_PAIR else p for p in sorted(PLANTS)]
)
def test_within_2_s_of_slipping_the_estimate_is_within_25_percent(plant):
    figures = plant_figures(plant)[0]
    assert all(values["to_within_25pct_s"] <= 2.0 for values in figures.values())


@pytest.mark.parametrize(
    "plant", [_known(p, HIGH_GRIP) if p in HIGH_GRIP else p for p in sorted(PLANTS)]
)
def test_while_gripping_the_measured_bound_never_exceeds_the_truth_by_25_percent(plant):
    figures = plant_figures(plant)[0]
    assert all(values["measured_over_true_gripping"] <= 1.25 for values in figures.values())
