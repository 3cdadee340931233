"""A user's first hour (issue 15): each mistake of the issue, run as the user would
(``python -m allocator.cli ...`` in a fresh folder), ends before any work with one
clear error line on stderr, no traceback, the documented exit code (2 usage, 3
unreachable; allocator/errors.py) and nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from allocator.service.zenoh_config import endpoint, free_port
from tests.helpers import PAPER, ROOT

SECURE = ROOT / "configs" / "zenoh" / "secure"
CLIENT = ["--zenoh-config", str(SECURE / "client.json5")]
CLOSED = "{closed}"  # replaced by a loopback endpoint nobody listens on
HUB = "{hub}"  # replaced by the endpoint of a secured hub (wrong-password cases)
WRONG = "{wrong}"  # replaced by a credentials file with a wrong password
P = str(PAPER)

#: (id, argv, exit code, text of the error line)
MISTAKES = [
    ("compare-negative-duration", ["compare", P, "--duration", "-5"], 2, "--duration: must be"),
    ("compare-zero-duration", ["compare", P, "--duration", "0"], 2, "--duration: must be"),
    ("compare-nan-duration", ["compare", P, "--duration", "nan"], 2, "--duration: must be"),
    ("compare-inf-duration", ["compare", P, "--duration", "inf"], 2, "--duration: must be"),
    ("compare-huge-duration", ["compare", P, "--duration", "1e6"], 2, "<= 3600 s"),
    ("run-negative-duration", ["run", P, "--mode", "qp", "--duration", "-5"], 2, "--duration"),
    ("plant-negative-duration", ["plant", P, "--duration", "-5"], 2, "--duration: must be"),
    ("plant-nan-duration", ["plant", P, "--duration", "nan"], 2, "--duration: must be"),
    ("record-negative-duration", ["record", "x.mcap", "--duration", "-1"], 2, "--duration"),
    ("modes-twice", ["compare", P, "--modes", "pinv,pinv"], 2, "mode(s) given twice: pinv"),
    ("unknown-mode", ["compare", P, "--modes", "naive,lqr"], 2, "unknown mode(s) lqr"),
    ("jobs-zero", ["compare", P, "--jobs", "0"], 2, "--jobs: must be at least 1"),
    # the oracle (sim/oracle.py) is the bound of a simulation, never a mode of the node
    ("serve-oracle", ["serve", P, "--mode", "oracle"], 2, "invalid choice: 'oracle'"),
    (
        "oracle-over-zenoh",
        ["compare", P, "--modes", "qp,oracle", "--transport", "zenoh", "--duration", "1"],
        2,
        "oracle: the bound runs in-process",
    ),
    (
        "oracle-recorded",
        ["run", P, "--mode", "oracle", "--duration", "1", "--record", "o.mcap"],
        2,
        "oracle: the bound runs in-process",
    ),
    ("health-timeout", ["health", "--timeout", "-1"], 2, "--timeout: must be"),
    ("serve-no-such-cpu", ["serve", P, "--cpu", "4096"], 2, "--cpu: 4096 is not a CPU"),
    ("plant-no-such-cpu", ["plant", P, "--cpu", "4096"], 2, "--cpu: 4096 is not a CPU"),
    (
        "out-is-a-file",
        ["run", P, "--mode", "qp", "--duration", "1", "--out", "README.md"],
        2,
        "--out: README.md is a file, not a folder",
    ),
    (
        "out-under-a-file",
        ["run", P, "--mode", "qp", "--duration", "1", "--out", "README.md/results"],
        2,
        "--out: cannot create README.md/results: README.md is a file",
    ),
    (
        "json-exists",
        ["run", P, "--mode", "qp", "--duration", "1", "--json", "README.md"],
        2,
        "--json: README.md exists; pass --force",
    ),
    (
        "out-holds-results",
        ["compare", P, "--duration", "1", "--out", "earlier"],
        2,
        "--out: earlier/ already holds files; pass --force",
    ),
    (
        "record-exists",
        ["compare", P, "--duration", "1", "--modes", "qp", "--record", "README.md"],
        2,
        "--record: README.md exists",
    ),
    ("record-file-exists", ["record", "README.md"], 2, "FILE: README.md exists"),
    ("replay-json-exists", ["replay", "x.mcap", "--json", "README.md"], 2, "--json: README.md"),
    ("plot-out-is-a-file", ["plot", "x.mcap", "--out", "README.md"], 2, "--out: README.md is a"),
    ("drive-json-exists", ["drive", P, "--json", "README.md"], 2, "--json: README.md exists"),
    ("missing-config", ["run", "missing.toml", "--mode", "qp"], 2, "no such file"),
    ("bad-config-value", ["run", "bad.toml", "--mode", "qp"], 2, "segments[0].speed"),
    # a secured hub that is not running (or a closed --connect endpoint)
    ("health-no-hub", ["health", *CLIENT, "--connect", CLOSED], 3, "cannot connect to"),
    ("drive-no-hub", ["drive", P, *CLIENT, "--connect", CLOSED], 3, "cannot connect to"),
    ("plant-no-hub", ["plant", P, *CLIENT, "--connect", CLOSED], 3, "cannot connect to"),
    ("record-no-hub", ["record", "x.mcap", *CLIENT, "--connect", CLOSED], 3, "cannot connect"),
    (
        "drive-closed-endpoint",  # a peer retries its endpoint: 30 s until drive gives up
        ["drive", P, "--connect", CLOSED],
        3,
        "within 30 s: is `pcv serve --vehicle pcv-1` running, and reachable on tcp/127.0.0.1:",
    ),
    # a running secured hub, the wrong password
    (
        "health-wrong-password",
        ["health", *CLIENT, "--zenoh-credentials", WRONG, "--connect", HUB],
        3,
        "refused the user/password of --zenoh-credentials",
    ),
    (
        "record-wrong-password",
        ["record", "x.mcap", *CLIENT, "--zenoh-credentials", WRONG, "--connect", HUB],
        3,
        "refused the user/password",
    ),
]
ZENOH = {"no-hub", "closed-endpoint", "wrong-password"}


def cases():
    for name, argv, code, text in MISTAKES:
        marks = [pytest.mark.zenoh] if any(name.endswith(z) for z in ZENOH) else []
        if name.startswith("plant-no-hub"):
            marks += [pytest.mark.dart]
        if name == "drive-closed-endpoint":
            marks += [pytest.mark.slow]
        yield pytest.param(argv, code, text, id=name, marks=marks)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    """A user's folder: a README.md, an earlier results folder, a bad config."""
    (tmp_path / "README.md").write_text("mine\n")
    (tmp_path / "earlier").mkdir()
    (tmp_path / "earlier" / "metrics.json").write_text("{}\n")
    (tmp_path / "bad.toml").write_text(
        PAPER.read_text()
        .replace("speed = 0.2", "speed = -0.2")
        .replace('vehicle = "vehicles/', f'vehicle = "{ROOT}/configs/vehicles/')
    )
    (tmp_path / "wrong.toml").write_text(
        'user = "operator"\npassword = "not-the-password"\ntest_only = true\n'
    )
    return tmp_path


def files_in(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize(("argv", "code", "text"), list(cases()))
def test_a_mistake_ends_with_one_line_and_its_exit_code_before_any_work(argv, code, text, folder):
    hub_session = None
    where = endpoint(free_port())
    if HUB in argv:
        from allocator.service.zenoh_config import loopback_config, open_session

        hub_session = open_session(
            loopback_config(
                listen=[where],
                config_file=SECURE / "allocator.json5",
                credentials=ROOT / "configs" / "zenoh" / "test-credentials" / "allocator.toml",
            )
        )
    argv = [
        a.replace(CLOSED, where).replace(HUB, where).replace(WRONG, str(folder / "wrong.toml"))
        for a in argv
    ]
    before = files_in(folder)
    try:
        result = subprocess.run(
            [sys.executable, "-m", "allocator.cli", *argv],
            cwd=folder,
            capture_output=True,
            text=True,
            timeout=180,
            check=False,
        )
    finally:
        if hub_session is not None:
            hub_session.close()
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr and ".rs:" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, result.stderr
    assert text in errors[0], errors[0]
    assert errors[0].startswith("pcv"), errors[0]
    assert result.stdout == ""
    assert files_in(folder) == before  # nothing written, nothing overwritten
