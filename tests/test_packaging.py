"""Packaging by use: the core install runs a vehicle; every extra is named when missing.

The ``slow`` tests build a fresh venv (no system site packages) and ``pip install`` a
copy of the repository, non-editable and with no extra (whatever the build backend of
pyproject.toml is; pip's cache makes it ~1 min), then, from outside the repository:
``import allocator`` and the wire and service layers work without the optional
packages, a ``Controller.step`` on the paper vehicle gives torques, ``pcv serve``
answers ``pcv health`` and stops cleanly at SIGINT, and the commands of an extra
exit 2 with the one line naming it. The other tests check the same messages in
process, with the optional module hidden from ``sys.modules``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest

from allocator.cli.main import main
from allocator.errors import MissingExtraError, PcvError, UnknownSolverError
from allocator.extras import EXTRA_MODULES, needs_extra, require_extra
from allocator.service.zenoh_config import endpoint, free_port
from tests.helpers import PAPER as PAPER_PATH
from tests.helpers import ROOT

PAPER = str(PAPER_PATH)
VEHICLE = str(ROOT / "configs" / "vehicles" / "paper-4pcv.toml")
SUITE = str(ROOT / "configs" / "campaigns" / "paper-seeds.toml")
OPTIONAL = sorted(module for modules in EXTRA_MODULES.values() for module in modules)
INSTALL_TIMEOUT = 1200.0  # [s] a bound against hangs: a cold cache or a compiled backend
COMMAND_TIMEOUT = 120.0  # [s] one pcv command or script in the fresh venv


def message(command: str, extra: str) -> str:
    return f"pcv: error: {command} needs the [{extra}] extra: pip install 'pcv-allocator[{extra}]'"


# ------------------------------------------------------------------ in process, fast


def hide(monkeypatch, *tops: str) -> None:
    """Make ``import top`` (and its loaded submodules) fail as if not installed."""
    for top in tops:
        for name in [n for n in sys.modules if n == top or n.startswith(top + ".")] or [top]:
            monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.parametrize(
    "argv, hidden, command, extra",
    [
        (["compare", PAPER], ["dartpy"], "pcv compare", "sim"),
        (["run", PAPER, "--mode", "qp"], ["dartpy"], "pcv run", "sim"),
        (["plant", PAPER], ["dartpy"], "pcv plant", "sim"),
        (["compare", PAPER], ["matplotlib"], "pcv compare", "plot"),  # before it simulates
        (
            ["run", PAPER, "--mode", "qp", "--record", "x.mcap"],
            ["mcap"],
            "pcv run --record",
            "record",
        ),
        (["record", "x.mcap"], ["mcap"], "pcv record", "record"),
        (["replay", "x.mcap"], ["mcap_protobuf"], "pcv replay", "record"),
        (["plot", "x.mcap"], ["mcap"], "pcv plot", "record"),
        (["plot", "x.mcap"], ["matplotlib"], "pcv plot", "plot"),
        (["campaign", SUITE], ["ray"], "pcv campaign", "campaign"),
        (["campaign", SUITE], ["pyarrow"], "pcv campaign", "campaign"),
        (["campaign", SUITE], ["dartpy"], "pcv campaign", "sim"),
        (["campaign", "report", "runs"], ["pyarrow"], "pcv campaign report", "campaign"),
        (["campaign", "report", "runs"], ["matplotlib"], "pcv campaign report", "plot"),
    ],
)
def test_a_command_without_its_extra_exits_2_with_one_line_naming_it(
    monkeypatch, capsys, tmp_path, argv, hidden, command, extra
):
    monkeypatch.chdir(tmp_path)
    hide(monkeypatch, *hidden)
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err == message(command, extra) + "\n"
    assert captured.out == "" and list(tmp_path.iterdir()) == []


@pytest.mark.dart
def test_a_run_without_the_record_extra_runs(monkeypatch, tmp_path):
    for name in [n for n in sys.modules if n.startswith("allocator.recording")]:
        monkeypatch.delitem(sys.modules, name)  # imported afresh, if at all
    hide(monkeypatch, "mcap", "mcap_protobuf")
    report = tmp_path / "report.json"
    assert (
        main(
            [
                "run",
                PAPER,
                "--mode",
                "qp",
                "--duration",
                "0.02",
                "--quiet",
                "--out",
                str(tmp_path / "out"),
                "--json",
                str(report),
            ]
        )
        == 0
    )
    assert set(json.loads(report.read_text())["modes"]) == {"qp"}


@pytest.mark.parametrize(
    "module, hidden, extra",
    [
        ("pcv_sim.dart_plant", "dartpy", "sim"),
        ("allocator.plot.figures", "matplotlib", "plot"),
        ("allocator.recording.reader", "mcap", "record"),
        ("allocator.recording.writer", "mcap_protobuf", "record"),
        ("allocator.model.kinematics_symbolic", "casadi", "test"),
        ("pcv_sim.campaign.table", "pyarrow", "campaign"),
        ("pcv_sim.campaign.report", "matplotlib", "plot"),
    ],
)
def test_a_module_without_its_extra_raises_a_missing_extra_error(
    monkeypatch, module, hidden, extra
):
    monkeypatch.delitem(sys.modules, module, raising=False)  # restored after the test
    hide(monkeypatch, hidden)
    with pytest.raises(MissingExtraError) as raised:
        __import__(module)
    error = raised.value
    assert isinstance(error, PcvError) and isinstance(error, ImportError)
    assert error.extra == extra and f"pip install 'pcv-allocator[{extra}]'" in str(error)
    assert "\n" not in str(error)


def test_only_the_modules_of_the_extra_are_reported_missing(monkeypatch):
    with pytest.raises(ModuleNotFoundError) as raised, needs_extra("sim", "a test"):
        import allocator_no_such_module  # noqa: F401
    assert not isinstance(raised.value, MissingExtraError)
    hide(monkeypatch, "mcap")
    with pytest.raises(ModuleNotFoundError) as raised, needs_extra("sim", "a test"):
        import mcap  # noqa: F401  (mcap is not the [sim] extra's)
    assert not isinstance(raised.value, MissingExtraError)
    require_extra("sim", "a test")  # dartpy is installed here: nothing raised


def test_a_qp_solver_of_an_extra_is_named_with_it(monkeypatch):
    import qpsolvers

    from allocator.allocation.backends import make_backend

    monkeypatch.setattr(
        qpsolvers, "available_solvers", [s for s in qpsolvers.available_solvers if s != "quadprog"]
    )
    with pytest.raises(
        UnknownSolverError,
        match=r"the \[test\] extra: pip install "
        r"'pcv-allocator\[test\]'",
    ):
        make_backend("quadprog")


# ------------------------------------------------------------- a fresh core install, slow


def clean_env() -> dict[str, str]:
    """The environment without what points into another Python installation."""
    drop = {"PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "PYTHONUSERBASE"}
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    return env


def run(
    args: list[str], cwd: Path, timeout: float = COMMAND_TIMEOUT
) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(
            args,
            cwd=cwd,
            env=clean_env(),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(
            f"{args} did not finish within {timeout:g} s:\n{exc.stdout}\n{exc.stderr}"
        ) from None


def copy_of_the_repository(destination: Path) -> Path:
    """What a clean clone holds (the tracked and the new, not ignored files), so the build
    neither sees nor leaves build outputs in the working tree."""
    listing = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        timeout=60,
        check=False,
    )
    if listing.returncode != 0:  # not a git checkout (e.g. an unpacked sdist): copy it all
        shutil.copytree(
            ROOT,
            destination,
            ignore=shutil.ignore_patterns(
                ".git",
                "build",
                "dist",
                "results",
                "*.egg-info",
                "__pycache__",
                ".*_cache",
                ".hypothesis",
            ),
        )
        return destination
    for name in filter(None, listing.stdout.decode().split("\0")):
        source = ROOT / name
        if source.is_file():  # a deleted but still listed file is skipped
            (destination / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination / name)
    return destination


@pytest.fixture(scope="module")
def core_venv(tmp_path_factory) -> Path:
    """The ``bin`` folder of a fresh venv holding ``pip install <repo>`` (no extra)."""
    base = tmp_path_factory.mktemp("core-install")
    source = copy_of_the_repository(base / "src")
    venv.EnvBuilder(with_pip=True, system_site_packages=False, clear=True).create(base / "venv")
    bin_dir = base / "venv" / "bin"
    installed = run(
        [str(bin_dir / "python"), "-m", "pip", "install", "-q", str(source)],
        base,
        timeout=INSTALL_TIMEOUT,
    )
    assert installed.returncode == 0, installed.stdout + installed.stderr
    return bin_dir


CORE_SCRIPT = """
import importlib.util, json, sys
import numpy as np
import allocator, allocator.wire, allocator.service.node, allocator.service.drive
import allocator.service.health, allocator.cli.main
from allocator import Controller, Reference, load_vehicle

optional = sys.argv[2].split(",")
controller = Controller(load_vehicle(sys.argv[1]), mode="qp", solver="daqp")
reference = Reference(np.array([0.1, 0.05, 0.0]), np.zeros(3), np.zeros(3))
out = controller.step(np.zeros(8), np.zeros(8), 0.005, reference)
print(json.dumps({"file": allocator.__file__, "torques": out.torques.tolist(),
                  "status": out.allocation.status,
                  "loaded": [m for m in optional if m in sys.modules],
                  "installed": [m for m in optional if importlib.util.find_spec(m)]}))
"""


@pytest.mark.slow
def test_the_core_install_runs_a_controller_step_without_the_extras(core_venv, tmp_path):
    result = run(
        [str(core_venv / "python"), "-c", CORE_SCRIPT, VEHICLE, ",".join(OPTIONAL)], tmp_path
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert Path(report["file"]).is_relative_to(core_venv.parent)  # not the repository's
    assert report["installed"] == [] and report["loaded"] == []
    torques = np.array(report["torques"])
    assert torques.shape == (8,) and np.all(np.isfinite(torques)) and np.any(torques != 0.0)
    assert report["status"] == "optimal"


@pytest.mark.slow
def test_the_install_adds_only_top_level_packages_named_for_the_product(core_venv, tmp_path):
    """Issue 15: the wheel installed generic top-level packages ``sim`` and ``proto`` into
    site-packages, where they could shadow a user's own modules."""
    script = (
        "import importlib.metadata as md\n"
        "tops = {t for t, dists in md.packages_distributions().items() if 'pcv-allocator' in dists"
        " and not t.startswith('_')}\n"
        "print(','.join(sorted(tops)))\n"
    )
    result = run([str(core_venv / "python"), "-c", script], tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["allocator,pcv_proto,pcv_sim"]


@pytest.mark.slow
def test_the_install_ships_the_configs_addressable_by_name(core_venv, tmp_path):
    """Issue 15: `pip install .` shipped no configs/, so `pcv compare configs/paper.toml`
    worked only in a checkout; the wheel carries them as allocator/configs."""
    script = (
        "from allocator.bundled_configs import bundled_experiments, resolve_config\n"
        "from allocator.config import read_toml\n"
        "path = resolve_config('paper')\n"
        "read_toml(path)\n"
        "print(path)\n"
        "print(','.join(bundled_experiments()))\n"
    )
    result = run([str(core_venv / "python"), "-c", script], tmp_path)
    assert result.returncode == 0, result.stderr
    path, names = result.stdout.splitlines()
    assert Path(path).is_relative_to(core_venv.parent)  # the installed copy
    assert path.endswith("allocator/configs/paper.toml")
    assert {"paper", "paper-per-frame"} <= set(names.split(","))


@pytest.mark.slow
@pytest.mark.zenoh
def test_the_core_install_serves_answers_health_and_stops_at_sigint(core_venv, tmp_path):
    where = endpoint(free_port())
    log_path = tmp_path / "serve.log"
    with open(log_path, "w") as log:  # a file, not a pipe nobody reads
        node = subprocess.Popen(
            [str(core_venv / "pcv"), "-v", "serve", PAPER, "--listen", where],
            cwd=tmp_path,
            env=clean_env(),
            stdout=log,
            stderr=log,
            text=True,
        )
    try:
        health = run(
            [str(core_venv / "pcv"), "health", "--connect", where, "--json", "--timeout", "60"],
            tmp_path,
        )
        assert health.returncode == 0, f"{health.stderr}\nserve log:\n{log_path.read_text()}"
        report = json.loads(health.stdout)
        assert report["vehicle"] == "pcv-1" and report["mode"] == "naive"  # the file's first
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
        try:
            code = node.wait(timeout=30)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()
            raise AssertionError(
                f"pcv serve did not stop at SIGINT:\n{log_path.read_text()}"
            ) from None
    text = log_path.read_text()
    assert code == 0, text
    assert "Traceback" not in text and "allocator node pcv-1 stopped" in text


@pytest.mark.slow
def test_the_core_install_names_the_extra_of_each_command(core_venv, tmp_path):
    for argv, command, extra in [
        (["compare", PAPER], "pcv compare", "sim"),
        (["run", PAPER, "--mode", "qp"], "pcv run", "sim"),
        (["plant", PAPER], "pcv plant", "sim"),
        (["record", "x.mcap"], "pcv record", "record"),
        (["replay", "x.mcap"], "pcv replay", "record"),
        (["plot", "x.mcap"], "pcv plot", "record"),
        (["campaign", SUITE], "pcv campaign", "sim"),
        (["campaign", "report", "runs"], "pcv campaign report", "campaign"),
    ]:
        result = run([str(core_venv / "pcv"), *argv], tmp_path)
        assert (result.returncode, result.stderr, result.stdout) == (
            2,
            message(command, extra) + "\n",
            "",
        ), argv
