"""bench/bench_soak.py: the soak's route (legs out and back, each starting where the last
ended), and its machinery for a few seconds (not timed): a normal end and a SIGTERM, each
with both children stopped, the table's fields present and its counters consistent."""

import json
import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from allocator.control.trajectory import Line, Sine, Trajectory
from bench.bench_soak import Route, main
from tests.helpers import PAPER, ROOT

#: the table's quantities (its first column)
QUANTITIES = (
    "duration (plant time)",
    "on time",
    "late",
    "held",
    "missed deadlines",
    "plant RSS after warm-up / at the end / peak [MiB]",
    "plant RSS growth",
    "allocator RSS after warm-up / at the end / peak [MiB]",
    "allocator RSS growth",
    "tracking error mean / max [cm]",
    "trajectory legs sent / confirmed",
    "allocator frames answered",
    "plant counters",
    "allocator counters",
    "load average start / end",
)
#: the rows of the targets named otherwise
ROWS = {"duration": "duration (plant time)", "legs accepted": "trajectory legs sent / confirmed"}
TARGETS = {"duration", "missed deadlines", "plant RSS growth", "allocator RSS growth"}


def _short_route_config(tmp_path):
    """The paper's experiment with a 2 s trajectory (a line, then a sine): legs every 2.5 s
    with ``--rest 0.5``."""
    text = PAPER.read_text()
    head, tail = text.split("[[trajectory.segments]]", 1)
    tail = tail[tail.index("[plant]") :]
    segments = (
        '[[trajectory.segments]]\nkind = "line"\nduration = 1.0\nspeed = 0.1\nramp = 0.5\n\n'
        '[[trajectory.segments]]\nkind = "sine"\nduration = 1.0\nspeed = 0.1\n'
        "amplitude = 0.01\nwavelength = 0.05\n\n"
    )
    path = tmp_path / "short.toml"
    path.write_text(head.replace('vehicle = "', f'vehicle = "{ROOT}/configs/') + segments + tail)
    return path


def _table(stdout):
    rows = {}
    for line in stdout.splitlines():
        if line.startswith("| ") and not line.startswith("| quantity"):
            cells = [cell.strip() for cell in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def _check_consistent(result, stdout):
    """The table's fields are there and its counters add up."""
    assert not result["problems"], stdout
    rows = _table(stdout)
    assert set(QUANTITIES) <= set(rows)
    assert set(result["targets"]) >= TARGETS
    for name, ok in result["targets"].items():
        row = ROWS.get(name, name)
        assert rows[row][-1] == ("PASS" if ok else "FAIL")
    n = result["periods"]
    assert n > 0
    assert n == result["on_time"] + result["late"] + result["held"]
    assert f"({n} periods" in rows["duration (plant time)"][0]
    assert rows["on time"][0].startswith(f"{result['on_time']} (")
    for node in ("plant", "allocator"):  # a row per counter
        for name, count in result[f"{node}_counts"].items():
            assert rows[f"{node}: {name}"][0] == str(count)
    assert result["missed_deadlines"] == result["plant_counts"].get("deadline: missed", 0)
    assert 0 < result["allocator_answered"] <= n + 1
    assert result["samples"]
    for rss in result["rss"].values():  # medians of windows after the warm-up, the peak
        assert rss["warm"][0] > 0 and rss["end"][0] > 0 and rss["peak"][0] >= rss["end"][0]
    assert all(s["plant"] > 0 and s["allocator"] > 0 for s in result["samples"])
    assert (
        np.isfinite(result["error_mean_cm"]) and result["error_max_cm"] >= result["error_mean_cm"]
    )


def test_the_route_goes_out_and_back_each_leg_from_where_the_last_ended():
    out = Trajectory(
        [Line(2.0, 0.5, 0.3, ramp=0.5), Sine(4.0, 0.4, 0.2, 1.0, -0.2)], (1.0, 2.0, 0.5)
    )
    route = Route(out, rest=1.0)
    assert route.cycle == 7.0
    for leg in range(4):
        start, end = route.start(leg), route.start(leg) + out.duration
        # each leg starts where the last one rests, and ends back at the start or the far end
        np.testing.assert_allclose(route.pose(start), route.pose(start - 1e-9), atol=1e-8)
        np.testing.assert_allclose(route.pose(end), route.pose(route.start(leg + 1) - 1e-9))
        far = out.reference(out.duration).pose
        np.testing.assert_allclose(
            route.pose(end), far if leg % 2 == 0 else out.start_pose, atol=1e-9
        )
    assert route.leg(1).duration == out.duration


@pytest.mark.slow
def test_a_short_soak_ends_with_the_table_and_consistent_counters(tmp_path, capsys):
    json_file = tmp_path / "soak.json"
    code = main(
        [
            "--config",
            str(_short_route_config(tmp_path)),
            "--duration",
            "6",
            "--warmup",
            "1",
            "--sample-interval",
            "0.5",
            "--rest",
            "0.5",
            "--json",
            str(json_file),
        ]
    )
    (result,) = json.loads(json_file.read_text())
    assert code == 1  # 6 s is below the duration target
    assert result["targets"]["duration"] is False and not result["interrupted"]
    _check_consistent(result, capsys.readouterr().out)
    assert result["periods"] == 6000
    assert (
        result["legs_sent"] == result["legs_confirmed"] == 2
    )  # legs 1 and 2, sent at 2.25 s, 4.75 s
    assert result["targets"]["legs accepted"]
    assert not any(name.startswith("trajectory:") for name in result["allocator_counts"])


@pytest.mark.slow
def test_sigterm_stops_both_children_and_prints_the_partial_table(tmp_path):
    json_file = tmp_path / "soak.json"
    command = [sys.executable, "-m", "bench.bench_soak", "--duration", "300", "--warmup", "1"]
    command += ["--sample-interval", "0.5", "--progress", "0.5", "--json", str(json_file)]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in process.stdout:  # wait for 3 s of plant time: 2 s after the warm-up
            lines.append(line)
            progress = re.match(r"# t (\d+) s: RSS plant", line)
            if progress and int(progress.group(1)) >= 3:
                break
        process.send_signal(signal.SIGTERM)
        stdout, _ = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    stdout = "".join(lines) + stdout
    assert process.returncode == 130, stdout
    assert "INTERRUPTED: partial" in stdout
    (result,) = json.loads(json_file.read_text())
    assert result["interrupted"] and not result["targets"]["duration"]
    _check_consistent(result, stdout)
    assert result["periods"] < 300_000
    pids = re.search(r"allocator pid (\d+), plant pid (\d+)", stdout).groups()
    for pid in map(int, pids):  # both children ended (and were reaped)
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
