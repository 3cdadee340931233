"""bench/compare_metrics.py: bit-for-bit comparison of two ``pcv compare --json`` files,
nested keys by name, keys of a newer schema listed as added (no difference), keys a
file lacks a difference."""

import copy

from bench.compare_metrics import compare, differences
from tests.helpers.records import slipping_record


def _payload(record):
    return {"config": "a.toml", "duration_s": 1.0, "seed": 1, "modes": {"qp": record.metrics()}}


def test_the_same_run_is_identical_whatever_the_timings():
    before = _payload(slipping_record())
    after = copy.deepcopy(before)
    after["modes"]["qp"]["wall_s"] = 99.0
    after["config"] = "b.toml"
    assert compare(before, after) == ([], [])


def test_a_per_wheel_difference_is_named_by_its_path():
    before = _payload(slipping_record())
    after = copy.deepcopy(before)
    after["modes"]["qp"]["wheels"]["3"]["max_abs_slip_roll"] = 9.0
    assert differences(before, after) == [("qp", "wheels.3.max_abs_slip_roll", 10.0, 9.0)]


def test_a_file_of_the_first_schema_against_the_per_wheel_one():
    new = _payload(slipping_record())
    old = copy.deepcopy(new)
    del old["modes"]["qp"]["wheels"]
    assert compare(old, new) == ([], ["qp wheels"])  # added: no difference
    found, added = compare(new, old)
    assert found == [("qp", "wheels", "{...}", "<missing>")] and added == []


def test_a_missing_mode_differs():
    before = _payload(slipping_record())
    after = {**before, "modes": {}}
    assert differences(before, after) == [("qp", "(the mode)", "run", "<missing>")]
