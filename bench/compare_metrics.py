"""Are two ``pcv compare --json`` files the same run? Every metric must be equal to the
bit; the wall-clock fields (``wall_s``, ``solve_us_p50``, ``solve_us_p99``) and the
config path are left out, since they differ between any two runs.

    python3 -m bench.compare_metrics BEFORE.json AFTER.json

Prints ``identical`` or each differing (mode, key, before, after); exits 0 or 1.
"""

from __future__ import annotations

import argparse
import json
import sys

TIMING = {"wall_s", "solve_us_p50", "solve_us_p99"}


def without_timings(value: object) -> object:
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in TIMING}
    return value


def differences(before: dict, after: dict) -> list[tuple[str, str, object, object]]:
    """(mode or "", key, before, after) for every entry that differs."""
    a, b = without_timings(before), without_timings(after)
    assert isinstance(a, dict) and isinstance(b, dict)
    found = [
        ("", key, a.get(key), b.get(key))
        for key in sorted((set(a) | set(b)) - {"config"})
        if key != "modes" and a.get(key) != b.get(key)
    ]
    modes_a, modes_b = a.get("modes", {}), b.get("modes", {})
    for mode in sorted(set(modes_a) | set(modes_b)):
        ma, mb = modes_a.get(mode, {}), modes_b.get(mode, {})
        found += [
            (mode, key, ma.get(key), mb.get(key))
            for key in sorted(set(ma) | set(mb))
            if ma.get(key) != mb.get(key)
        ]
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before")
    parser.add_argument("after")
    args = parser.parse_args()
    with open(args.before) as a, open(args.after) as b:
        found = differences(json.load(a), json.load(b))
    for mode, key, x, y in found:
        print(f"{mode or '(run)'} {key}: {x!r} -> {y!r}")
    if not found:
        print("identical (wall-clock timings excluded)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
