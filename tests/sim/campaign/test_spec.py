"""Campaign files into run specs (pcv_sim/campaign/spec.py): every run validated before any
starts, bad values named with the file, the key and the value."""

import re

import pytest

from allocator.errors import ConfigError
from pcv_sim.campaign.spec import load_campaign, runs_left
from tests.helpers import PAPER, ROOT
from tests.helpers.campaign import flat_experiment, write_campaign

SUITE = ROOT / "configs" / "campaigns" / "paper-seeds.toml"


def test_the_shipped_suite_is_the_paper_over_ten_seeds_and_four_modes():
    campaign = load_campaign(SUITE)
    assert campaign.name == "paper-seeds"
    assert campaign.scenarios == ("paper",) and campaign.seeds == tuple(range(10))
    assert len(campaign.runs) == 40
    assert {run.mode for run in campaign.runs} == {"naive", "pd", "pinv", "qp"}
    assert all(run.duration == 100.0 for run in campaign.runs)  # the paper's, no override
    assert len({run.run_id for run in campaign.runs}) == 40


def test_runs_span_scenarios_parameters_seeds_and_modes(tmp_path):
    path = write_campaign(tmp_path, axes={"controller.qp.slip": [5.0, 80.0]})
    campaign = load_campaign(path)
    assert campaign.scenarios == ("paper", "flat")
    assert len(campaign.runs) == 2 * 2 * 2 * 2
    run = next(r for r in campaign.runs if r.parameters["controller.qp.slip"] == 80.0)
    assert run.experiment.settings.allocator.weights.slip == 80.0  # through the config parsing
    assert run.experiment.seed == run.seed and run.experiment.duration == 1.0
    assert {r.experiment.seed for r in campaign.runs} == {0, 1}


def test_run_ids_are_stable_and_name_every_run_apart(tmp_path):
    first = load_campaign(write_campaign(tmp_path, axes={"controller.kp": [[4, 4, 4], [8, 8, 8]]}))
    again = load_campaign(write_campaign(tmp_path, axes={"controller.kp": [[4, 4, 4], [8, 8, 8]]}))
    assert [r.run_id for r in first.runs] == [r.run_id for r in again.runs]
    assert len({r.run_id for r in first.runs}) == len(first.runs)
    done = {first.runs[0].run_id, first.runs[3].run_id}
    assert runs_left(first.runs, done) == [r for i, r in enumerate(first.runs) if i not in (0, 3)]


def test_seeds_as_a_list_a_glob_and_an_array_of_tables_index(tmp_path):
    (tmp_path / "suite").mkdir()
    (tmp_path / "suite" / "a.toml").write_text(
        PAPER.read_text().replace('"vehicles/', f'"{ROOT}/configs/vehicles/')
    )
    path = tmp_path / "c.toml"
    path.write_text(
        'experiments = "suite/*.toml"\nseeds = [3, 7]\nmodes = ["qp"]\n'
        "[parameters.axes]\nterrain.models.1.mu_high = [0.05]\n"  # a bare dotted key
    )
    campaign = load_campaign(path)
    assert campaign.name == "c" and campaign.seeds == (3, 7)
    assert [r.scenario for r in campaign.runs] == ["paper", "paper"]
    terrain = campaign.runs[0].experiment.terrain
    assert terrain is not None and terrain.data["models"][1]["mu_high"] == 0.05


def test_random_sampling_is_seeded(tmp_path):
    text = (
        f'experiments = ["{PAPER}"]\nmodes = ["qp"]\n[parameters]\nsampling = "random"\n'
        "samples = 4\nseed = 3\n[parameters.axes]\n"
        '"controller.qp.slip" = {low = 1.0, high = 100.0, log = true}\n'
        '"controller.qp.friction_faces" = [4, 8]\n'
    )
    (tmp_path / "r.toml").write_text(text)
    first, again = load_campaign(tmp_path / "r.toml"), load_campaign(tmp_path / "r.toml")
    assert first.parameter_sets == again.parameter_sets and len(first.parameter_sets) == 4
    assert all(1.0 <= p["controller.qp.slip"] <= 100.0 for p in first.parameter_sets)
    assert {p["controller.qp.friction_faces"] for p in first.parameter_sets} <= {4, 8}


def error_of(tmp_path, **kwargs):
    path = write_campaign(tmp_path, **kwargs)
    with pytest.raises(ConfigError) as raised:
        load_campaign(path)
    return path, raised.value


@pytest.mark.parametrize(
    "kwargs, key, words",
    [
        (dict(seeds=0), "seeds", "count"),
        (dict(seeds=[1, 1]), "seeds", "distinct"),
        (dict(modes=["qp", "fast"]), "modes", "among"),
        (dict(duration=-1.0), "duration", "> 0"),
        (dict(timeout=0), "timeout", "> 0"),
        (dict(experiments=["missing.toml"]), "experiments", "no such file"),
        (dict(experiments=["none-*.toml"]), "experiments", "no experiment file matches"),
        (dict(name="a/b"), "name", "must match"),
        (dict(speed=3), "speed", "unknown key"),
        (dict(axes={"controller.qp.slip": []}), "parameters.axes.controller.qp.slip", "non-empty"),
        (dict(axes={"seed": [1, 2]}), "parameters.axes.seed", "not a parameter"),
        (
            dict(axes={"controller.solver.x": [1]}),
            "parameters.axes.controller.solver.x",
            "not a table",
        ),
    ],
)
def test_a_bad_campaign_file_names_the_key(tmp_path, kwargs, key, words):
    path, error = error_of(tmp_path, **kwargs)
    assert error.path == str(path) and error.key == key, str(error)
    assert words in str(error)


def test_a_bad_parameter_value_fails_as_in_the_experiment_named_with_the_axis(tmp_path):
    path, error = error_of(tmp_path, axes={"controller.qp.slip": [20.0, -5.0]})
    assert error.path == str(path) and error.key == "parameters.axes.controller.qp.slip"
    assert error.value == -5.0
    assert re.search(
        r"qp\.slip: as controller\.qp\.slip of .*paper\.toml: .*must be .*>= 0", str(error)
    ), str(error)


def test_a_misspelt_setting_is_an_unknown_key_of_the_experiment(tmp_path):
    _, error = error_of(tmp_path, axes={"controller.qp.slipp": [1.0]})
    assert error.key == "parameters.axes.controller.qp.slipp" and "unknown key" in str(error)


def test_two_scenarios_of_one_name_are_refused(tmp_path):
    other = flat_experiment(tmp_path, name="paper")
    _, error = error_of(tmp_path, experiments=[str(PAPER), str(other)])
    assert error.key == "experiments" and "two experiments named 'paper'" in str(error)
