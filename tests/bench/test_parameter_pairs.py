"""bench.parameter_pairs on the committed distrust campaign (docs/results/paper-distrust)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from bench import parameter_pairs
from pcv_sim.campaign.table import read_rows

TABLE = Path(__file__).resolve().parents[2] / "docs" / "results" / "paper-distrust.parquet"
AXIS = "controller.friction.distrust_below"


def test_a_row_per_scenario_and_mode_and_the_ratios_of_the_table(capsys):
    assert parameter_pairs.main([str(TABLE), "--axis", AXIS, "--base", "0", "--value", "0.25"]) == 0
    out = capsys.readouterr().out
    rows = read_rows(TABLE)
    pairs = sorted({(r["scenario"], r["mode"]) for r in rows})
    lines = [line for line in out.splitlines() if line.startswith("| ")][1:]  # past the header
    assert [tuple(line.split(" | ")[:2]) for line in lines] == [(f"| {s}", m) for s, m in pairs]
    # qp's geometric mean over the scenarios, recomputed from the table
    error = {
        (r["scenario"], r["seed"], json.loads(r["parameters"])[AXIS]): r["mean_error_m"]
        for r in rows
        if r["mode"] == "qp"
    }
    scenarios = sorted({s for s, _ in pairs})
    per_scenario = [
        math.exp(
            sum(math.log(error[s, seed, 0.25] / error[s, seed, 0.0]) for seed in range(10)) / 10
        )
        for s in scenarios
    ]
    geo = math.exp(sum(map(math.log, per_scenario)) / len(per_scenario))
    assert f"# qp: geometric mean of the ratios over 3 scenarios {geo:.3f}" in out


def test_an_axis_not_in_the_table_is_one_line_and_exit_1(capsys):
    with pytest.raises(SystemExit) as exit_:
        parameter_pairs.main([str(TABLE), "--axis", "no.such", "--base", "0", "--value", "1"])
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no.such" in err
