"""Campaigns on a local Ray (pcv_sim/campaign/tasks.py, ``pcv campaign``): every run is a
row, a run gives the same metrics on any worker, failures are rows, and a campaign
killed midway resumes. One local Ray (2 CPUs, loopback) for the module; the small
campaign is 2 scenarios x 2 seeds x 2 modes x 1 s simulated."""

import importlib.util
import os
import signal
import subprocess
import sys
import time

import pytest

from allocator.cli.main import main
from allocator.errors import PlantError
from pcv_sim.campaign.spec import load_campaign
from pcv_sim.campaign.table import DETERMINISTIC_METRICS, RunTable
from pcv_sim.campaign.tasks import LOOPBACK, RayEngine, run_spec
from tests.helpers import ROOT
from tests.helpers.campaign import write_campaign

pytestmark = pytest.mark.dart

if importlib.util.find_spec("ray") is None:  # not imported here: the engine sets its env first
    pytest.skip("the [campaign] extra is not installed", allow_module_level=True)


@pytest.fixture(scope="module")
def engine():
    with RayEngine(cpus=2) as engine:
        yield engine


@pytest.fixture(scope="module")
def finished(engine, tmp_path_factory):
    """The small campaign, run once: (campaign, table, counts)."""
    folder = tmp_path_factory.mktemp("small")
    campaign = load_campaign(write_campaign(folder))
    table = RunTable(folder / "runs")
    counts = engine.run(campaign.name, campaign.runs, table, campaign.timeout)
    return campaign, table, counts


def test_the_local_ray_listens_on_loopback_only(engine):
    import ray

    assert ray.util.get_node_ip_address() == LOOPBACK
    assert engine.capacity() == 2


def test_every_run_of_the_campaign_is_a_row(finished):
    campaign, table, counts = finished
    assert counts == {"ok": 8, "error": 0, "timeout": 0}
    rows = table.rows()
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in campaign.runs)
    assert all(r["status"] == "ok" and r["mean_error_m"] > 0 for r in rows)
    assert len({r["worker"] for r in rows}) >= 2  # both CPUs worked

    def errors(scenario):
        return {r["mean_error_m"] for r in rows if r["scenario"] == scenario and r["mode"] == "qp"}

    assert len(errors("flat")) == 1  # no randomness: the seeds repeat one run
    assert len(errors("paper")) == 2  # wheel 1's random friction differs by seed


def test_a_run_gives_the_same_metrics_on_any_worker(engine, finished):
    campaign, table, _ = finished
    spec = next(r for r in campaign.runs if r.scenario == "paper" and r.mode == "qp")
    twice = [row for row in engine.rows(campaign.name, [spec, spec], campaign.timeout) if row]
    assert len(twice) == 2
    assert twice[0]["worker"] != twice[1]["worker"]  # two processes ran it at once
    first = next(r for r in table.rows() if r["run_id"] == spec.run_id)
    for key in DETERMINISTIC_METRICS:
        assert twice[0][key] == twice[1][key] == first[key], key


def raising_task(campaign, spec, timeout):
    """A task that raises on seed 1 (the engine's task hook; workers import it by name)."""
    if spec.seed == 1:
        raise PlantError("the simulation diverged (planted)")
    return run_spec(campaign, spec, timeout)


def test_a_task_that_raises_is_an_error_row(engine, tmp_path):
    campaign = load_campaign(
        write_campaign(tmp_path, experiments=[str(ROOT / "configs" / "paper.toml")])
    )
    table = RunTable(tmp_path / "runs")
    counts = engine.run(campaign.name, campaign.runs, table, campaign.timeout, task=raising_task)
    assert counts == {"ok": 2, "error": 2, "timeout": 0}
    rows = table.rows()
    assert len(rows) == 4
    for row in rows:
        if row["seed"] == 1:
            assert row["status"] == "error" and row["mean_error_m"] is None
            assert row["error"] == "PlantError: the simulation diverged (planted)"
            assert "raising_task" in row["error_detail"]
        else:
            assert row["status"] == "ok" and row["error"] is None


def test_a_run_past_its_timeout_is_a_timeout_row(engine, finished):
    campaign, _, _ = finished
    rows = [row for row in engine.rows(campaign.name, campaign.runs[:1], timeout=0.001) if row]
    assert [row["status"] for row in rows] == ["timeout"]
    assert rows[0]["error"].startswith("timeout: the run took more than") and rows[0]["worker"]


def wait_for(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


@pytest.mark.slow
def test_a_campaign_killed_midway_resumes_where_it_stopped(engine, tmp_path, capsys):
    path = write_campaign(tmp_path, seeds=3)  # 12 runs
    out = tmp_path / "out"
    table = RunTable(out / "runs")
    command = [sys.executable, "-m", "allocator.cli", "campaign", str(path), "--out", str(out)]
    process = subprocess.Popen(
        [*command, "--cpus", "1", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        wait_for(lambda: table.done_ids() or process.poll() is not None, 180, "the first row")
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=90)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, output
    before = {row["run_id"]: row for row in table.rows()}
    assert 1 <= len(before) < 12, output

    capsys.readouterr()
    assert main(["campaign", str(path), "--out", str(out), "--quiet"]) == 2  # no --resume
    assert "add --resume" in capsys.readouterr().err
    assert main(["campaign", str(path), "--out", str(out), "--resume", "--quiet"]) == 0
    assert f"{len(before)} in {table.folder}, {12 - len(before)} to run" in capsys.readouterr().out
    after = {row["run_id"]: row for row in table.rows()}
    assert sorted(after) == sorted(r.run_id for r in load_campaign(path).runs)
    for run_id, row in before.items():  # written once, kept
        assert after[run_id]["finished_at"] == row["finished_at"]
    assert (out / "report.md").is_file() and (out / "error.png").is_file()
