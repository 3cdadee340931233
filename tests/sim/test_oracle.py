"""The oracle reference mode (pcv_sim/oracle.py, issue 13 item 7): the qp mode's law and QP
fed the plant's truth. On a slip-exciting scenario it runs, its error is finite, the
pose it feeds back is the truth, and its pyramids carry the true per-wheel mu."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from allocator.errors import ConfigError
from pcv_sim.experiment import experiment_from_table, load_experiment, run_mode
from pcv_sim.oracle import ORACLE, SIM_MODES

SCENARIO = Path(__file__).resolve().parents[2] / "configs" / "scenarios" / "one-wheel-ice-1.toml"


def test_the_oracle_is_a_simulation_mode_after_the_controllers():
    assert SIM_MODES == ("naive", "pd", "pinv", "qp", ORACLE)


@pytest.mark.slow
def test_the_oracle_runs_on_the_truth_with_a_finite_error():
    experiment = load_experiment(SCENARIO).with_duration(3.0)
    record = run_mode(experiment, ORACLE)
    metrics = record.metrics()
    assert record.mode == ORACLE
    assert np.isfinite(metrics["mean_error_m"]) and metrics["mean_error_m"] < 0.05
    assert record.actual is not None
    # the pose fed back is the plant's at the frame controlled: the truth logged after
    # the previous period (the estimate equals the truth, period by period)
    np.testing.assert_array_equal(record.estimated[1:], record.actual[:-1])
    np.testing.assert_allclose(record.estimated[0], experiment.trajectory.start_pose, atol=1e-3)
    assert metrics["fallbacks"] == 0
    limits = experiment.vehicle.torque_max
    assert np.all(np.abs(record.torques) <= limits + 1e-9)


def test_the_oracle_feeds_the_true_mu_into_the_pyramids(monkeypatch):
    from allocator.allocation.allocator import Allocator

    loads = []
    original = Allocator._allocate

    def spy(self, wrench, steer, slip, normal_load, *rest):
        loads.append(np.array(normal_load))
        return original(self, wrench, steer, slip, normal_load, *rest)

    monkeypatch.setattr(Allocator, "_allocate", spy)
    experiment = load_experiment(SCENARIO).with_duration(0.01)
    run_mode(experiment, ORACLE)
    static = experiment.vehicle.normal_load_static
    true_mu = loads[-1] / static * experiment.vehicle.mu
    # wheel 1 is on ice (mu 0.015-0.025), the others on the floor (0.7-0.9)
    assert 0.015 <= true_mu[0] <= 0.025
    assert np.all((true_mu[1:] >= 0.7) & (true_mu[1:] <= 0.9))
    log = run_mode(experiment, ORACLE).mu_true
    assert log is not None
    np.testing.assert_allclose(true_mu, log[-2])  # the truth of the frame controlled


def test_the_oracle_runs_the_qp_modes_qp_with_a_mild_shrink_of_the_true_mu():
    from pcv_sim.oracle import ORACLE_MU_SLIP, OracleController

    experiment = load_experiment(SCENARIO)
    oracle = OracleController(experiment.vehicle, experiment.settings, lambda: None)
    assert oracle.allocator.qp is not None
    weights = experiment.settings.allocator.weights
    # the true mu is not shrunk again as the qp mode's unknown mu is (mu_slip 20): 1 only
    assert ORACLE_MU_SLIP == 1.0
    assert oracle.allocator.qp.weights == dataclasses.replace(weights, mu_slip=1.0)
    # the rest of the qp mode's settings are the oracle's
    assert oracle.allocator.config.null_space_gain == experiment.settings.allocator.null_space_gain


def test_an_experiment_may_list_the_oracle_and_the_default_stays_the_four():
    from allocator.config import read_toml

    root = read_toml(SCENARIO)
    assert load_experiment(SCENARIO).modes == ("naive", "pd", "pinv", "qp")
    root.data["modes"] = ["qp", "oracle"]
    assert experiment_from_table(root).modes == ("qp", "oracle")
    root.data["modes"] = ["qp", "truth"]
    with pytest.raises(ConfigError, match="oracle"):
        experiment_from_table(root)
