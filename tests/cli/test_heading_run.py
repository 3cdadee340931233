"""``pcv run`` in process on a trajectory with a heading profile (issue 13 item 4): the
vehicle turns on the spot, drives while it yaws, and follows the path with its heading
tangent, and the tracking error (E(t), eq. 26) and the heading error stay bounded."""

import json
import math
import textwrap

import numpy as np
import pytest

from allocator.cli.main import main
from allocator.recording.reader import read_recording, record_of_recording
from tests.helpers import VEHICLE_PATH

pytestmark = [pytest.mark.dart, pytest.mark.slow]

EXPERIMENT = f"""
    name = "heading"
    vehicle = "{VEHICLE_PATH}"
    seed = 1
    modes = ["qp"]
    [controller]
    kp = [4.0, 4.0, 4.0]
    kd = [4.0, 4.0, 4.0]
    [trajectory]
    start_pose = [0.0, 0.0, 0.0]
    blend = 0.5
    stop_ramp = 1.0
    [[trajectory.segments]]            # turn on the spot to face north-east
    kind = "hold"
    duration = 1.5
    [trajectory.segments.heading]
    kind = "waypoints"
    points = [[0.0, 0.0], [1.5, 45.0]]
    [[trajectory.segments]]            # drive north-east, yawing at 30 deg/s
    kind = "line"
    duration = 3.0
    speed = 0.3
    direction_deg = 45.0
    ramp = 1.0
    heading = {{ kind = "rate", rate_deg = 30.0, ramp = 1.0 }}
    [[trajectory.segments]]            # a left arc, heading along it
    kind = "circle"
    duration = 2.0
    speed = 0.3
    radius = 1.0
    direction_deg = 120.0
    heading = {{ kind = "tangent" }}
"""


def test_pcv_run_tracks_a_trajectory_with_a_heading_profile(tmp_path):
    path, out = tmp_path / "heading.toml", tmp_path / "out"
    path.write_text(textwrap.dedent(EXPERIMENT))
    report, recording = tmp_path / "run.json", tmp_path / "run.mcap"
    code = main(
        [
            "run",
            str(path),
            "--mode",
            "qp",
            "--quiet",
            "--out",
            str(out),
            "--json",
            str(report),
            "--record",
            str(recording),
        ]
    )
    assert code == 0
    metrics = json.loads(report.read_text())["modes"]["qp"]
    assert metrics["max_error_m"] < 0.005 and metrics["mean_error_m"] < 0.002, metrics
    assert metrics["fallbacks"] == 0
    record = record_of_recording(read_recording(recording), require_truth=True)
    desired, actual = np.asarray(record.desired), np.asarray(record.actual)
    assert np.ptp(desired[:, 2]) > math.radians(100)  # it turned: 45 + 75 + 34 deg and more
    heading_error = np.abs(np.remainder(desired[:, 2] - actual[:, 2] + np.pi, 2 * np.pi) - np.pi)
    assert heading_error.max() < math.radians(0.5), math.degrees(heading_error.max())
