"""The results table (sim/campaign/table.py), its statistics (stats.py) and the report
(report.py), on rows made here: no Ray, no simulation."""

import json
import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from allocator.errors import InputError
from allocator.evaluation.run_record import RunRecord
from sim.campaign.report import summary_markdown, write_report
from sim.campaign.spec import load_campaign
from sim.campaign.stats import mean_interval, paired_differences, summarize
from sim.campaign.table import METRIC_COLUMNS, SCHEMA, RunTable, read_rows, result_row
from tests.helpers.campaign import write_campaign


def small_record(rng, mode="qp"):
    n = 50
    return RunRecord(
        mode,
        np.arange(1, n + 1) * 1e-3,
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 8)),
        rng.normal(size=(n, 8)),
        np.full(n, 1e-5),
        np.ones((n, 8), bool),
        {"optimal": n},
        wall=0.5,
        actual=rng.normal(size=(n, 3)),
        contact_slip=np.abs(rng.normal(size=(n, 4))),
    )


@pytest.fixture
def campaign(tmp_path):
    return load_campaign(write_campaign(tmp_path))


def test_every_metric_of_the_json_schema_is_a_column(rng):
    assert set(small_record(rng).metrics()) == set(METRIC_COLUMNS)
    assert set(METRIC_COLUMNS) <= set(SCHEMA.names)


def test_rows_round_trip_and_name_the_finished_runs(tmp_path, rng, campaign):
    table = RunTable(tmp_path / "runs")
    assert table.done_ids() == set()
    metrics = small_record(rng).metrics()
    first, second = campaign.runs[:2]
    table.write(result_row("small", first, metrics=metrics, worker="host:1"))
    table.write(
        result_row("small", second, status="error", error="PlantError: diverged", error_detail="tb")
    )
    (tmp_path / "runs" / ".partial.parquet.7.tmp").write_bytes(b"cut")  # a write killed midway
    assert table.done_ids() == {first.run_id, second.run_id}
    rows = {row["run_id"]: row for row in table.rows()}
    ok, failed = rows[first.run_id], rows[second.run_id]
    for key, value in metrics.items():
        assert ok[key] == value, key
    assert (ok["status"], ok["worker"], ok["seed"], ok["mode"]) == (
        "ok",
        "host:1",
        first.seed,
        first.mode,
    )
    assert failed["status"] == "error" and failed["error"] == "PlantError: diverged"
    assert failed["mean_error_m"] is None and failed["statuses"] is None


def test_reading_what_is_not_a_table_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_rows(tmp_path / "missing")
    with pytest.raises(InputError, match="no Parquet file"):
        read_rows(tmp_path)
    (tmp_path / "x.parquet").write_text("not parquet")
    with pytest.raises(InputError, match="not a Parquet file"):
        read_rows(tmp_path)


def test_the_interval_is_students_t():
    x = [0.051, 0.048, 0.060, 0.055, 0.047]
    interval = mean_interval(x)
    low, high = scipy_stats.t.interval(0.95, len(x) - 1, loc=np.mean(x), scale=scipy_stats.sem(x))
    assert interval.low == pytest.approx(low) and interval.high == pytest.approx(high)
    assert interval.n == 5 and interval.mean == pytest.approx(np.mean(x))
    assert math.isnan(mean_interval([1.0]).low) and mean_interval([]).n == 0


def rows_of(errors):
    """Rows of scenario -> mode -> [mean E per seed] (None: the run failed)."""
    rows = []
    for scenario, modes in errors.items():
        for mode, values in modes.items():
            for seed, value in enumerate(values):
                rows.append(
                    {
                        "campaign": "c",
                        "run_id": f"{scenario}-{mode}-{seed}",
                        "scenario": scenario,
                        "parameters": "{}",
                        "seed": seed,
                        "mode": mode,
                        "duration_s": 1.0,
                        "status": "ok" if value is not None else "error",
                        "error": None if value is not None else "PlantError: diverged",
                        "mean_error_m": value,
                    }
                )
    return rows


def test_paired_differences_go_seed_by_seed():
    rows = rows_of(
        {
            "paper": {
                "pinv": [0.050, 0.060, 0.070, 0.055],
                "qp": [0.045, 0.058, 0.071, None],  # seed 3 failed: not paired
            }
        }
    )
    (paired,) = paired_differences(rows)
    assert (paired.mode, paired.baseline, paired.difference.n) == ("qp", "pinv", 3)
    assert paired.difference.mean == pytest.approx((-0.005 - 0.002 + 0.001) / 3)
    assert paired.better_fraction == pytest.approx(2 / 3)
    qp = next(s for s in summarize(rows) if s.mode == "qp")
    assert qp.failed == 1 and qp.value.n == 3


def test_a_scenario_without_randomness_is_said_to_be_one(tmp_path):
    rows = rows_of(
        {
            "paper": {"pinv": [0.05, 0.06], "qp": [0.04, 0.05]},
            "flat": {"pinv": [0.01, 0.01], "qp": [0.02, 0.02]},
        }
    )
    text = summary_markdown(rows)
    assert "flat: identical results across seeds" in text
    assert "paper: identical" not in text
    paths = write_report(rows, tmp_path)
    assert [p.name for p in paths] == ["report.md", "error.png", "paired.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    assert "![error](error.png)" in (tmp_path / "report.md").read_text()


def test_a_sweep_has_its_figure(tmp_path):
    rows = []
    for slip in (5.0, 20.0, 80.0):
        for row in rows_of({"paper": {"pinv": [0.05, 0.06], "qp": [0.04 + slip / 1e3, 0.05]}}):
            row["parameters"] = json.dumps({"controller.qp.slip": slip})
            rows.append(row)
    paths = write_report(rows, tmp_path)
    assert "sweep-controller.qp.slip.png" in [p.name for p in paths]
    assert "controller.qp.slip = 5, 20, 80" in (tmp_path / "report.md").read_text()


def test_the_oracle_is_the_bound_of_its_scenario():
    rows = rows_of({"paper": {"pinv": [0.06, 0.06], "qp": [0.04, 0.05], "oracle": [0.02, 0.025]}})
    text = summary_markdown(rows)
    assert "| paper | oracle (bound) | 2 |" in text
    assert "## Against the oracle bound" in text
    assert "| paper | qp | 2.00 |" in text and "| paper | pinv | 2.67 |" in text
    assert "against the oracle" not in summary_markdown(rows_of({"paper": {"qp": [0.04]}})).lower()
