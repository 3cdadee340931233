"""The scenario suite (configs/scenarios/, docs/experiments.md, issue 13 item 6): every
scenario loads and validates, is addressable by name, and excites slip: more than 1 %
of its periods have some wheel's true contact slip above 1 cm/s (a scenario that does
not, tests nothing). Each runs in the qp mode over its first seconds only (the slip
of each begins there), so the whole suite is about a minute on 2 cores."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from allocator.bundled_configs import configs_folder, resolve_config
from pcv_sim.experiment import load_experiment, run_mode
from pcv_sim.terrain import terrain_from_dict

SCENARIOS = Path(__file__).resolve().parents[2] / "configs" / "scenarios"
#: scenario -> simulated time [s] of the test run (its first seconds)
TEST_DURATION = {
    "one-wheel-ice-1": 6.0,
    "one-wheel-ice-3": 6.0,
    # 8 s: with the friction estimate in its pyramids the qp mode keeps both low-mu wheels
    # near grip over the first 4 s (0.5 % of the periods excited); 30 % over 8 s
    "two-adjacent-wheels": 8.0,
    "two-diagonal-wheels": 8.0,
    "all-low-mu-stop-go": 8.0,
    "ice-strip-accel-turn": 4.0,
    "rotating-translation": 8.0,
    "yawing-translation": 4.0,
    "paper-4096": 30.0,
    "paper-1024": 6.0,
    "mu-drop-in-turn": 7.0,
    "creep-tyres": 30.0,
}


def test_the_suite_has_its_scenarios():
    assert sorted(p.stem for p in SCENARIOS.glob("*.toml")) == sorted(TEST_DURATION)
    assert len(TEST_DURATION) >= 10


@pytest.mark.parametrize("name", sorted(TEST_DURATION))
def test_a_scenario_loads_validates_and_is_addressable_by_name(name):
    experiment = load_experiment(SCENARIOS / f"{name}.toml")
    assert experiment.name == name and experiment.modes == ("naive", "pd", "pinv", "qp")
    folder = configs_folder()
    assert folder is not None
    assert Path(resolve_config(f"scenarios/{name}")) == folder / "scenarios" / f"{name}.toml"


@pytest.mark.parametrize("name", sorted(TEST_DURATION))
def test_a_scenario_depends_on_its_seed(name):
    # every scenario's ground is drawn from the seed, the slippery part (mu < 0.3: the ice,
    # the drop, the low floor, where the wheels slip) too, so its seeds are different
    # runs and a campaign's interval over them means something
    experiment = load_experiment(SCENARIOS / f"{name}.toml")
    assert experiment.terrain is not None
    terrain = terrain_from_dict(experiment.terrain)
    corners = np.array([[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]])
    times = np.arange(0.0, 20.0, 0.05)  # the contacts sweep x from 0 to 2 m (the strip)

    def ground(seed):
        terrain.reset(seed)
        return np.array([terrain.mu(t, corners + np.array([t / 10.0, 0.0])) for t in times])

    first, second = ground(0), ground(1)
    slippery = first < 0.3
    assert np.all(np.isfinite(first)) and slippery.any()
    assert not np.array_equal(first[slippery], second[slippery])
    np.testing.assert_array_equal(first, ground(0))  # and the same seed, the same ground


def test_the_paper_scenarios_differ_from_the_paper_only_in_the_encoders():
    paper = tomllib.loads((SCENARIOS.parent / "paper.toml").read_text())
    del paper["name"], paper["vehicle"]
    for counts in (4096, 1024):
        scenario = tomllib.loads((SCENARIOS / f"paper-{counts}.toml").read_text())
        assert scenario["motor_driver"].pop("counts_per_rev") == counts
        del scenario["name"], scenario["vehicle"]
        assert scenario == paper


def test_the_creep_scenario_is_the_paper_on_creeping_tyres():
    paper = tomllib.loads((SCENARIOS.parent / "paper.toml").read_text())
    scenario = tomllib.loads((SCENARIOS / "creep-tyres.toml").read_text())
    assert scenario["plant"].pop("creep_compliance") == 3.5e-5  # [(m/s)/N], docs/plant.md
    for table in (paper, scenario):
        del table["name"], table["vehicle"]
    assert scenario == paper


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TEST_DURATION))
def test_a_scenario_excites_slip(name):
    experiment = load_experiment(SCENARIOS / f"{name}.toml").with_duration(TEST_DURATION[name])
    metrics = run_mode(experiment, "qp").metrics()
    assert metrics["slip_excited_fraction"] > 0.01
    assert metrics["fallbacks"] == 0


def test_the_suite_campaign_runs_every_scenario():
    pytest.importorskip("pyarrow")
    from pcv_sim.campaign.spec import load_campaign

    campaign = load_campaign(SCENARIOS.parent / "campaigns" / "suite.toml")
    assert sorted(Path(p).stem for p in campaign.experiments) == sorted(TEST_DURATION)
    assert campaign.seeds == (0, 1, 2, 3, 4)
    # the four modes and the oracle, the bound each scenario is read against
    assert campaign.modes == ("naive", "pd", "pinv", "qp", "oracle")
