"""``pcv drive``: a trajectory sent to a running ``pcv serve``, followed in lockstep
with ``pcv plant``; all three as processes on free loopback ports.

No timing is asserted: the plant runs a fixed number of lockstep periods, the
trajectory is confirmed before the plant starts, so which frames use it is fixed.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from allocator.service.drive import load_drive_trajectory
from allocator.service.zenoh_config import endpoint, free_port
from tests.helpers.service import PAPER, Node, PcvProcess, stopped_at_exit

pytestmark = [pytest.mark.zenoh]

# along +y, unlike the paper's sine along +x
TRAJECTORY = """
[trajectory]
start_pose = [0.0, 0.0, 0.0]

[[trajectory.segments]]
kind = "line"
duration = 5.0
speed = 0.2
direction_deg = 90.0
ramp = 0.5
"""


@pytest.mark.dart
@pytest.mark.slow
def test_drive_sends_the_trajectory_the_allocator_then_follows(tmp_path):
    path = tmp_path / "line.toml"
    path.write_text(TRAJECTORY)
    summary_file = tmp_path / "drive.json"
    allocator, drive_here = endpoint(free_port()), endpoint(free_port())
    serve = Node("veh-d", "--listen", allocator)
    # the client listens too and the plant connects to it, for the truth (peers do not forward)
    drive = PcvProcess(
        "-v",
        "drive",
        PAPER,
        "--vehicle",
        "veh-d",
        "--connect",
        allocator,
        "--listen",
        drive_here,
        "--trajectory",
        str(path),
        "--json",
        str(summary_file),
    )
    with stopped_at_exit(serve, drive):
        drive.wait_for_log("trajectory sent")  # confirmed: in effect from the next frame
        plant = PcvProcess(
            "-v",
            "plant",
            PAPER,
            "--vehicle",
            "veh-d",
            "--connect",
            allocator,
            "--connect",
            drive_here,
            "--duration",
            "0.5",
        )
        with stopped_at_exit(plant):
            assert plant.wait(timeout=120) == 0, plant.log[-4000:]
        assert drive.stop() == 0, drive.log[-4000:]
        assert serve.stop() == 0, serve.log[-4000:]

    summary = json.loads(summary_file.read_text())
    assert summary["start_stamp"] == 0.0  # no plant yet: t = 0 at plant stamp 0
    assert summary["states"] > 100 and summary["first_seq"] == 0
    assert summary["last_seq"] >= summary["states"] - 1
    # every state's desired pose is the sent line's, none the paper's sine
    assert summary["following"] == summary["states"] and summary["first_following_seq"] == 0
    assert summary["max_deviation_m"] <= 1e-9
    assert summary["errors"] > 0 and math.isfinite(summary["max_error_m"])
    assert summary["max_error_m"] < 0.05
    sent = load_drive_trajectory(PAPER, path)
    paper = load_drive_trajectory(PAPER)
    assert np.hypot(*(sent.reference(0.5).pose[:2] - paper.reference(0.5).pose[:2])) > 0.01
    x, y, _ = summary["pose"]
    assert y > 0.02 and abs(x) < abs(y)  # moved along +y
    assert "veh-d: 500 lockstep period(s)" in plant.log
    assert f"{summary['states']} state(s)" in drive.out and "seq " in drive.out
    assert "rejected" not in drive.log


def test_drive_ends_after_its_duration_without_a_plant(tmp_path):
    summary_file = tmp_path / "drive.json"
    where = endpoint(free_port())
    serve = Node("veh-e", "--listen", where)
    drive = PcvProcess(
        "drive",
        PAPER,
        "--vehicle",
        "veh-e",
        "--connect",
        where,
        "--duration",
        "0.5",
        "--json",
        str(summary_file),
    )
    with stopped_at_exit(serve, drive):
        assert drive.wait(timeout=60) == 0, drive.log[-4000:]
        assert serve.stop() == 0
    summary = json.loads(summary_file.read_text())
    assert summary["states"] == 0 and summary["start_stamp"] == 0.0
    assert "no allocator state received" in drive.out
    assert "trajectory replace" in serve.log


def test_drive_without_an_allocator_fails_with_exit_code_3(monkeypatch, tmp_path):
    import allocator.service.drive as client
    import allocator.service.node as node
    from allocator.cli.main import main

    monkeypatch.setattr(client, "START_TIMEOUT", 0.5)
    monkeypatch.setattr(node, "stop_on_signals", lambda stop: None)  # keep pytest's SIGINT
    assert main(["drive", PAPER, "--connect", endpoint(free_port()), "--duration", "5"]) == 3
