"""The pcv command: comparison outputs and errors."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from allocator.cli.main import main
from tests.helpers import PAPER, ROOT

JSON_KEYS = {
    "mean_error_m",
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "mean_abs_slip",
    "torque_rms_nm",
    "solve_us_p50",
    "solve_us_p99",
    "fallbacks",
    "wall_s",
}


@pytest.mark.dart
@pytest.mark.slow
def test_compare_writes_json_table_and_figures(tmp_path, capsys):
    out, report = tmp_path / "out", tmp_path / "report.json"
    code = main(
        [
            "compare",
            str(PAPER),
            "--modes",
            "naive,qp",
            "--duration",
            "0.3",
            "--quiet",
            "--out",
            str(out),
            "--json",
            str(report),
        ]
    )
    assert code == 0
    payload = json.loads(report.read_text())
    assert payload["transport"] == "inproc" and payload["duration_s"] == 0.3
    assert set(payload["modes"]) == {"naive", "qp"}
    for metrics in payload["modes"].values():
        assert set(metrics) >= JSON_KEYS
        assert len(metrics["mean_abs_slip"]) == 8 and len(metrics["torque_rms_nm"]) == 8
        assert list(metrics["wheels"]) == ["1", "2", "3", "4"]
        for i, wheel in enumerate(metrics["wheels"].values()):
            assert wheel["mean_abs_slip_steer"] == metrics["mean_abs_slip"][2 * i + 1]
            assert wheel["mean_contact_slip_mps"] == metrics["mean_contact_slip_mps"][i]
    assert json.loads((out / "metrics.json").read_text())["modes"].keys() == payload["modes"].keys()
    for name in ("path.png", "slip.png", "error.png", "table.md"):
        assert (out / name).stat().st_size > 0
    printed = capsys.readouterr().out
    assert "| qp |" in printed and "modes: naive = odometry over all 8 encoders" in printed
    assert "19.18" not in printed  # 0.3 s: not the paper's 100 s run, no paper figures


def test_the_paper_figures_are_shown_for_the_paper_scenario_only():
    from allocator.cli.experiments import format_table, shows_paper_figures
    from pcv_sim.experiment import load_experiment

    paper = load_experiment(PAPER)
    assert paper.duration == 100.0 and shows_paper_figures(paper)
    assert not shows_paper_figures(paper.with_duration(5.0))
    assert not shows_paper_figures(dataclasses.replace(paper, name="mine"))
    table = format_table([], paper=True)
    assert "| paper: common PD (fig. 5) | 19.18 |" in table
    assert "| paper: proposed (fig. 6) | 5.24 |" in table
    assert "closest to our naive" in table and "19.18" not in format_table([])


def test_the_table_shows_a_slip_of_wheel_3_in_wheel_3s_column():
    """Regression (issue 13 item 8): the table showed wheel 1 only."""
    from allocator.cli.experiments import WHEELS_LEGEND, format_table
    from tests.helpers.records import slipping_record

    table = format_table([slipping_record("pinv", wheel=3)])
    header, _, row = table.splitlines()[:3]
    cells = dict(zip(header.strip("|").split(" | "), row.strip("|").split(" | "), strict=True))
    assert [f"wheel {k}" in cells for k in range(1, 5)] == [True] * 4
    roll, steer_contact = cells["wheel 3"].split(", ")
    steer, contact = steer_contact.split("; ")
    assert float(roll) > 1.0 and float(steer) == 0.101 and float(contact) > 30.0  # [mm/s]
    for k in (1, 2, 4):
        assert cells[f"wheel {k}"].strip() == "0.001, 0.001; 0.0"
    assert WHEELS_LEGEND in table


def test_bad_config_names_key_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        PAPER.read_text()
        .replace("speed = 0.2", "speed = -0.2")
        .replace('vehicle = "vehicles/', f'vehicle = "{ROOT}/configs/vehicles/')
    )
    assert main(["run", str(bad), "--mode", "qp"]) == 2
    err = capsys.readouterr().err
    assert "trajectory.segments[0].speed" in err and "-0.2" in err and str(bad) in err


def test_unknown_mode_is_a_usage_error():
    with pytest.raises(SystemExit) as info:
        main(["compare", str(PAPER), "--modes", "naive,lqr"])
    assert info.value.code == 2


def test_console_script_exit_code(tmp_path):
    missing = tmp_path / "missing.toml"
    result = subprocess.run(
        [sys.executable, "-m", "allocator.cli", "run", str(missing), "--mode", "qp"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "no such file" in result.stderr


@pytest.mark.zenoh
def test_health_without_an_allocator_fails_with_exit_code_3():
    from allocator.service.zenoh_config import endpoint, free_port

    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "allocator.cli",
            "health",
            "--vehicle",
            "nobody",
            "--listen",
            endpoint(free_port()),
            "--timeout",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 3
    assert "no allocator node answers on pcv/nobody/health" in result.stderr


@pytest.mark.parametrize("value", ["-5", "0", "nan", "inf", "1e6", "abc"])
@pytest.mark.parametrize(
    "command",
    [
        ["compare", str(PAPER)],
        ["run", str(PAPER), "--mode", "qp"],
        ["plant", str(PAPER)],
        ["drive", str(PAPER)],
        ["record", "never-written.mcap"],
    ],
    ids=lambda c: c[0],
)
def test_a_bad_duration_is_a_usage_error_before_any_work(
    command, value, capsys, tmp_path, monkeypatch
):
    """Regression (issue 15): --duration -5 ended in a numpy ValueError after the plant
    was built, 1e6 in a 59.6 GiB allocation; now argparse refuses it with one line."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--duration", value])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --duration: must be" in err and "Traceback" not in err
    assert not (tmp_path / "never-written.mcap").exists()


def test_version_is_the_installed_distributions(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"pcv {version('pcv-allocator')}"


def test_a_bundled_experiment_is_addressable_by_name(tmp_path, monkeypatch):
    from allocator.bundled_configs import bundled_experiments, resolve_config

    monkeypatch.chdir(tmp_path)  # not the checkout: the name, not configs/paper.toml
    assert {"paper", "paper-per-frame"} <= set(bundled_experiments())
    assert Path(resolve_config("paper")).read_text() == PAPER.read_text()
    assert resolve_config("mine.toml") == "mine.toml"  # a path stays a path
    (tmp_path / "paper").write_text("a file of the user's")
    assert resolve_config("paper") == "paper"  # an existing file wins


def test_an_unknown_experiment_name_is_a_usage_error_naming_the_bundled_ones(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["compare", "papr"])
    assert exit_info.value.code == 2
    assert "no such file or bundled experiment: 'papr' (bundled: paper" in capsys.readouterr().err


def test_a_negative_gain_names_its_value_once(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        PAPER.read_text()
        .replace("kp = [4.0, 4.0, 4.0]", "kp = [-4.0, 4.0, 4.0]")
        .replace('vehicle = "vehicles/', f'vehicle = "{ROOT}/configs/vehicles/')
    )
    assert main(["run", str(bad), "--mode", "qp"]) == 2
    err = capsys.readouterr().err
    assert err == f"pcv: error: {bad}: controller.kp: gains must be >= 0 (got [-4.0, 4.0, 4.0])\n"


def test_every_option_of_every_command_has_a_help_line():
    import argparse

    from allocator.cli.main import build_parser

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    missing = [
        f"{name} {action.option_strings or action.dest}"
        for name, parser in commands.choices.items()
        for action in parser._actions
        if not action.help
    ]
    assert missing == []


def test_the_signal_line_is_logged_under_the_commands_logger(caplog, monkeypatch):
    import signal
    import threading

    from allocator.cli.common import stop_on_signals

    handlers = {}
    monkeypatch.setattr(
        signal, "signal", lambda signum, handler: handlers.update({signum: handler})
    )
    stop = threading.Event()
    stop_on_signals(stop, "pcv.plant")
    with caplog.at_level("INFO"):
        handlers[signal.SIGTERM](signal.SIGTERM, None)
    assert stop.is_set()
    assert [(r.name, r.getMessage()) for r in caplog.records] == [
        ("pcv.plant", "SIGTERM: stopping")
    ]


def test_the_table_labels_the_oracle_the_bound():
    from allocator.cli.experiments import MODES_LEGEND, ORACLE_LEGEND, format_table
    from tests.helpers.records import slipping_record

    plain = format_table([slipping_record("qp")])
    assert MODES_LEGEND in plain and ORACLE_LEGEND not in plain
    table = format_table([slipping_record("qp"), slipping_record("oracle")])
    assert table.splitlines()[3].startswith("| oracle (bound) |")
    assert ORACLE_LEGEND in table and "the bound" in ORACLE_LEGEND


def test_serve_and_plant_take_cpu_and_realtime():
    from allocator.cli.main import build_parser

    parser = build_parser()
    args = parser.parse_args(["serve", "paper", "--cpu", "1", "--realtime"])
    assert (args.cpu, args.realtime) == (1, True)
    args = parser.parse_args(["plant", "paper"])
    assert (args.cpu, args.realtime) == (None, False)


def test_serve_and_plant_take_a_spin_in_seconds(capsys):
    from allocator.cli.main import build_parser

    parser = build_parser()
    assert parser.parse_args(["plant", "paper", "--spin", "0.001"]).spin == 0.001
    assert parser.parse_args(["plant", "paper"]).spin is None  # the node's default
    assert parser.parse_args(["serve", "paper", "--spin", "0"]).spin == 0.0
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["plant", "paper", "--spin", "2"])
    assert exit_info.value.code == 2
    assert "argument --spin: must be >= 0 and <= 1 s. Got: 2" in capsys.readouterr().err
