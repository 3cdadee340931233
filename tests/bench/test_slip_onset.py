"""bench.slip_onset on half a second of the paper's scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import slip_onset

PAPER = Path(__file__).resolve().parents[2] / "configs" / "paper.toml"


def test_a_row_per_step_with_every_wheel_and_joint(capsys):
    args = [str(PAPER), "--mode", "pinv", "--start", "0", "--end", "0.5", "--step", "0.25"]
    assert slip_onset.main(args) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 0.")]
    assert [row.split(" | ")[0] for row in rows] == ["| 0.00", "| 0.25"]
    for row in rows:
        cells = row.strip("| ").split(" | ")
        assert abs(float(cells[1])) < 1.0  # [deg] no heading error yet at the start
        assert [len(cell.strip("[]").split()) for cell in cells[2:]] == [4, 8, 4, 4, 1, 2]


def test_an_empty_span_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_:
        slip_onset.main([str(PAPER), "--start", "2", "--end", "1"])
    assert exit_.value.code == 2
    assert "--start" in capsys.readouterr().err
