"""``pcv campaign``: its user errors exit 2 with one line before any Ray starts, and
``pcv campaign report`` regenerates a report from a table (no Ray in this module; the
campaigns themselves run in tests/sim/campaign/test_tasks.py)."""

import subprocess
import sys

import pytest

from allocator.cli.main import main
from pcv_sim.campaign.spec import load_campaign
from pcv_sim.campaign.table import RunTable, result_row
from tests.helpers import ROOT
from tests.helpers.campaign import write_campaign


def run_pcv(args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "allocator.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_a_bad_campaign_file_exits_2_naming_the_key_before_ray_starts(tmp_path):
    path = write_campaign(tmp_path, axes={"controller.qp.slip": [20.0, -1.0]})
    result = run_pcv(["campaign", str(path), "--out", str(tmp_path / "out")], ROOT)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"pcv: error: {path}: parameters.axes.controller.qp.slip: ")
    assert "-1.0" in line and result.stdout == ""
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--cpus", "2", "--address", "127.0.0.1:6379"], "--cpus: sets the local Ray's CPUs"),
        (["extra.parquet"], "only `pcv campaign report TABLE` takes a second argument"),
    ],
)
def test_bad_arguments_exit_2(tmp_path, capsys, extra, message):
    path = write_campaign(tmp_path)
    assert main(["campaign", str(path), *extra]) == 2
    assert message in capsys.readouterr().err


def test_a_table_already_there_needs_resume(tmp_path, capsys):
    path = write_campaign(tmp_path)
    campaign = load_campaign(path)
    RunTable(tmp_path / "out" / "runs").write(
        result_row(campaign.name, campaign.runs[0], status="error", error="E: x")
    )
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "already holds 1 runs: add --resume" in capsys.readouterr().err


def test_report_regenerates_the_report_of_a_table(tmp_path, capsys):
    campaign = load_campaign(write_campaign(tmp_path))
    table = RunTable(tmp_path / "c" / "runs")
    for i, spec in enumerate(campaign.runs):
        metrics = {"mean_error_m": 0.05 + 0.01 * spec.seed + 0.001 * i, "fallbacks": 0}
        table.write(result_row(campaign.name, spec, metrics=metrics))
    assert main(["campaign", "report", str(table.folder)]) == 0
    out = capsys.readouterr().out
    assert "| paper | qp | 2 |" in out and "qp − pinv" in out
    assert {p.name for p in (tmp_path / "c").iterdir()} == {
        "runs",
        "report.md",
        "error.png",
        "paired.png",
    }
    assert main(["campaign", "report", str(tmp_path / "c"), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "report.md").read_text() == (tmp_path / "c" / "report.md").read_text()


def test_report_of_nothing_exits_2(tmp_path, capsys):
    assert main(["campaign", "report", str(tmp_path / "missing")]) == 2
    assert "TABLE: no such file or folder" in capsys.readouterr().err
    assert main(["campaign", "report"]) == 2
    assert "needs the table" in capsys.readouterr().err
