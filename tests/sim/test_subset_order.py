"""The subset choice's first key (docs/estimator.md, eq. N9) at a creeping wheel's onset.

paper-4096 seed 3, qp, the first 8.25 s: at 7.7-8.0 s wheel 1 starts to creep on its
ice (true contact slip still below 1 cm/s). With ``subset_order = "joints"`` (the most
joints first) the test leaves out steer_4, a gripping joint, whose 7-joint subset with a
biased yaw rate passes, and the heading estimate turns by ~0.5 deg; with ``"wheels"``
(the fewest wheels touched first) wheel 1 is left out as a whole and the heading holds.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pcv_sim.experiment import load_experiment, run_mode

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "scenarios" / "paper-4096.toml"
ONSET, END = 7.75, 8.25  # [s]


def _run(order: str):
    experiment = load_experiment(CONFIG)
    estimator = dataclasses.replace(experiment.settings.estimator, subset_order=order)
    settings = dataclasses.replace(experiment.settings, estimator=estimator)
    experiment = dataclasses.replace(experiment, seed=3, duration=END, settings=settings)
    left_out, heading = [], []

    def on_step(k, frame, out, next_frame, truth):
        left_out.append(~out.estimate.subset)
        heading.append(out.pose[2] - truth.pose[2])

    run_mode(experiment, "qp", on_step=on_step)
    period = experiment.plant_config.control_period
    onset = slice(round(ONSET / period), round(END / period))
    return np.array(left_out)[onset], np.degrees(heading[-1])


@pytest.mark.parametrize("order", ["joints", "wheels"])
def test_at_a_creeping_wheel_s_onset(order):
    left_out, heading = _run(order)
    if order == "joints":  # the gripping steer_4 out, the heading turned
        assert left_out[:, 7].mean() > 0.3
        assert abs(heading) > 0.2
    else:  # wheel 1 out (from 8.0 s on in every frame), steer_4 never, the heading held
        assert left_out[:, :2].all(axis=1).mean() > 0.5
        assert left_out[-250:, :2].all()
        assert not left_out[:, 7].any()
        assert abs(heading) < 0.05
