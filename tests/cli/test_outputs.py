"""Results folders and output checks of the pcv commands (allocator/cli/outputs.py)."""

import pytest

from allocator.cli.outputs import new_results_folder, output_file, output_folder
from allocator.errors import InputError


def test_each_run_gets_its_own_folder_and_latest_points_at_the_newest(tmp_path):
    base = tmp_path / "results" / "paper"
    now = 1_800_000_000.0
    first = new_results_folder(base, now)
    (first / "metrics.json").write_text("first")
    second = new_results_folder(base, now)  # the same second: a suffix, not a reuse
    third = new_results_folder(base, now + 1)
    assert first.name + "-2" == second.name and third != second
    assert (first / "metrics.json").read_text() == "first"
    assert (base / "latest").resolve() == third.resolve()
    assert sorted(p.name for p in base.iterdir() if not p.name.startswith(".")) == sorted(
        [first.name, second.name, third.name, "latest"]
    )


def test_outputs_are_refused_unless_forced(tmp_path):
    existing = tmp_path / "a.json"
    existing.write_text("{}")
    with pytest.raises(InputError, match="exists; pass --force"):
        output_file("--json", str(existing))
    assert output_file("--json", str(existing), force=True) == existing
    full = tmp_path / "out"
    full.mkdir()
    assert output_folder("--out", str(full)) == full  # empty: fine
    (full / "table.md").write_text("x")
    with pytest.raises(InputError, match="already holds files"):
        output_folder("--out", str(full))
    assert output_folder("--out", str(full), force=True) == full
    with pytest.raises(InputError, match="is a file, not a folder"):
        output_folder("--out", str(existing))
    with pytest.raises(InputError, match="is a folder, not a file"):
        output_file("--json", str(full))
