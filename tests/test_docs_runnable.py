"""Every Python block of README.md and docs/ runs as written, and so does every
script of examples/ (issue 15: the README and docs/api.md snippets failed with
``NameError: name 'steer' is not defined``, docs/security.md's was a placeholder).

A block is marked on the line before its fence: ``<!-- runnable -->`` (run here, in a
fresh folder that has the repository's ``configs/``), ``<!-- runnable: after `pcv
...` -->`` (run here after that command) or ``<!-- runnable: <where> -->`` (needs
running nodes; run by the test named there). An unmarked block fails the test, so a
new block is either run or says why not.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import ROOT

DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(?:^(?P<mark><!--[^\n]*-->)\n)?^```python\n(?P<code>.*?)^```", re.S | re.M)
AFTER = re.compile(r"<!-- runnable: after `(?P<command>pcv [^`]+)` -->")
EXAMPLES = ROOT / "examples"


def blocks() -> list:
    found = []
    for document in DOCUMENTS:
        text = document.read_text()
        for match in BLOCK.finditer(text):
            line = text[: match.start("code")].count("\n")
            name = f"{document.relative_to(ROOT)}:{line}"
            found.append(pytest.param(match["mark"] or "", match["code"], id=name))
    return found


def run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=300, check=False)


@pytest.fixture
def user_folder(tmp_path: Path) -> Path:
    """A fresh folder with the repository's configs/ (the docs' paths are relative)."""
    (tmp_path / "configs").symlink_to(ROOT / "configs", target_is_directory=True)
    return tmp_path


@pytest.mark.parametrize(("mark", "code"), blocks())
def test_each_python_block_of_the_docs_runs_as_written(mark, code, user_folder, request):
    assert mark.startswith("<!-- runnable"), (
        "mark the block <!-- runnable --> (run here) or <!-- runnable: <where> --> "
        "(run elsewhere) on the line before its fence"
    )
    after = AFTER.fullmatch(mark)
    if mark != "<!-- runnable -->" and after is None:
        return  # run by the test the mark names
    if after is not None:
        pytest.importorskip("dartpy")
        setup = run(
            [sys.executable, "-m", "allocator.cli", *shlex.split(after["command"])[1:]],
            user_folder,
        )
        assert setup.returncode == 0, setup.stderr
    result = run([sys.executable, "-c", code], user_folder)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr


def test_the_library_api_example_estimates_the_slip_and_allocates(tmp_path):
    result = run([sys.executable, str(EXAMPLES / "library_api.py")], tmp_path)
    assert result.returncode == 0, result.stderr
    assert "slip ratio of roll_1: 0.3" in result.stdout
    assert "pinv: " in result.stdout and "qp: " in result.stdout


def test_the_custom_scenario_and_vehicle_load():
    from pcv_sim.experiment import load_experiment

    experiment = load_experiment(EXAMPLES / "custom-scenario.toml")
    assert experiment.vehicle.name == "custom-4pcv" and experiment.vehicle.total_mass == 120.0
    trajectory = experiment.trajectory
    assert trajectory.blend == 1.0 and trajectory.stop_ramp == 2.0
    assert len(trajectory.velocity_steps()) == 2 and max(trajectory.velocity_steps()) > 0.09
    assert experiment.duration == pytest.approx(8.0 + 5.2 + 6.0 + 2.0)


@pytest.mark.dart
def test_the_custom_scenario_runs(tmp_path):
    out = tmp_path / "out"
    result = run(
        [
            sys.executable,
            "-m",
            "allocator.cli",
            "run",
            str(EXAMPLES / "custom-scenario.toml"),
            "--mode",
            "qp",
            "--duration",
            "0.5",
            "--quiet",
            "--out",
            str(out),
        ],
        tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert (out / "metrics.json").is_file() and "| qp |" in result.stdout
