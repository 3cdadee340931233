"""bench.suite_summary on the committed suite table (docs/results/suite)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bench import suite_summary
from pcv_sim.campaign.stats import summarize
from pcv_sim.campaign.table import read_rows

SUITE = Path(__file__).resolve().parents[2] / "docs" / "results" / "suite"


def test_the_summary_has_a_row_per_scenario_and_the_geometric_mean_of_the_table(capsys):
    assert suite_summary.main([str(SUITE)]) == 0
    out = capsys.readouterr().out
    rows = read_rows(SUITE)
    scenarios = sorted({r["scenario"] for r in rows})
    lines = [line for line in out.splitlines() if line.startswith("| ")]
    assert [line.split(" | ")[0][2:] for line in lines[1:]] == scenarios  # header, then each
    means = {(s.scenario, s.mode): s.value.mean for s in summarize(rows)}
    ratios = [means[s, "qp"] / means[s, "pinv"] for s in scenarios]
    geomean = math.exp(sum(map(math.log, ratios)) / len(ratios))
    assert f"over the {len(scenarios)} scenarios: {geomean:.3f}" in out


def test_a_missing_table_is_one_line_and_exit_1(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        suite_summary.main([str(tmp_path / "nothing")])
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nothing" in err
