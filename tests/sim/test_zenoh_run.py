"""``pcv compare --transport zenoh`` (pcv_sim/zenoh_run.py) on a long run: the same
metrics as in process, to the bit, on a quiet machine and beside two processes that
burn a CPU each (issue 14 item 1).

Regression: the lockstep plant collected the allocator's states in O(N^2) under one
fixed 10 s deadline, so runs of 30 s or more failed (``PlantError: 83056 allocator
state(s) missing``) whatever the load. Each run is bounded (a subprocess timeout
against hangs, not a timing requirement); the burners are killed whatever happens.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bench.compare_metrics import differences
from tests.helpers import PAPER, ROOT

pytestmark = [pytest.mark.dart, pytest.mark.zenoh, pytest.mark.slow]

DURATION = 60.0  # [s] simulated: 60 000 lockstep periods, twice past the old failure
MODE = "qp"
BOUND = 1800.0  # [s] wall-clock bound on one run (a hang, not a speed requirement)


def _compare(tmp_path, transport: str) -> dict:
    """The ``--json`` metrics of ``pcv compare`` over ``transport``."""
    out = tmp_path / f"{transport}.json"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "allocator.cli",
            "compare",
            str(PAPER),
            "--transport",
            transport,
            "--modes",
            MODE,
            "--duration",
            str(DURATION),
            "--json",
            str(out),
            "--out",
            str(tmp_path / transport),
            "--quiet",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=BOUND,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    payload = json.loads(out.read_text())
    assert payload["transport"] == transport and payload["duration_s"] == DURATION
    return payload


@pytest.fixture(scope="module")
def in_process(tmp_path_factory) -> dict:
    return _compare(tmp_path_factory.mktemp("inproc"), "inproc")


def _assert_same_metrics(in_process: dict, over_zenoh: dict) -> None:
    """Every metric equal to the bit (bench/compare_metrics.py's rule: wall-clock
    timings excluded), the transport aside."""
    found = differences({"modes": in_process["modes"]}, {"modes": over_zenoh["modes"]})
    assert found == [], found
    assert over_zenoh["modes"][MODE]["statuses"] == in_process["modes"][MODE]["statuses"]


def test_regression_compare_over_zenoh_failed_on_runs_of_30_s_or_more(tmp_path, in_process):
    _assert_same_metrics(in_process, _compare(tmp_path, "zenoh"))


def test_compare_over_zenoh_beside_two_cpu_burning_processes_equals_in_process(
    tmp_path, in_process
):
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        over_zenoh = _compare(tmp_path, "zenoh")
        assert all(burner.poll() is None for burner in burners)  # they burned throughout
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
    _assert_same_metrics(in_process, over_zenoh)
