"""Are two ``pcv compare --json`` files the same run? Every metric must be equal to the
bit; the wall-clock fields (``wall_s``, ``solve_us_p50``, ``solve_us_p99``) and the
config path are left out, since they differ between any two runs.

    python3 -m bench.compare_metrics BEFORE.json AFTER.json

Nested entries are compared key by key (``qp wheels.3.max_abs_slip_roll``). A key that
only AFTER has (a newer schema, e.g. the per-wheel ``wheels`` against a file written
before them) is listed as added and is no difference; a key that AFTER lacks is one
(a consumer of BEFORE's schema would break). Prints ``identical`` or each differing
(mode, key, before, after); exits 0 or 1.
"""

from __future__ import annotations

import argparse
import json
import sys

TIMING = {"wall_s", "solve_us_p50", "solve_us_p99"}
MISSING = "<missing>"


def without_timings(value: object) -> object:
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in TIMING}
    return value


def _compared(
    prefix: str, a: dict, b: dict, skip: frozenset[str] = frozenset()
) -> tuple[list[tuple[str, object, object]], list[str]]:
    """(key, before, after) of the entries of ``a`` that ``b`` lacks or has otherwise,
    recursing into dicts (dotted keys); and the keys only ``b`` has."""
    found: list[tuple[str, object, object]] = []
    added: list[str] = []
    for key in sorted((set(a) | set(b)) - skip, key=str):
        name = f"{prefix}{key}"
        if key not in a:
            added.append(name)
        elif key not in b:
            found.append((name, "{...}" if isinstance(a[key], dict) else a[key], MISSING))
        elif isinstance(a[key], dict) and isinstance(b[key], dict):
            inner, more = _compared(f"{name}.", a[key], b[key])
            found += inner
            added += more
        elif a[key] != b[key]:
            found.append((name, a[key], b[key]))
    return found, added


def compare(before: dict, after: dict) -> tuple[list[tuple[str, str, object, object]], list[str]]:
    """(mode or "", key, before, after) for every entry that differs, and the keys
    (``mode key``) only ``after`` has. A mode only one side has differs as a whole."""
    a, b = without_timings(before), without_timings(after)
    assert isinstance(a, dict) and isinstance(b, dict)
    run, added = _compared("", a, b, frozenset({"config", "modes"}))
    found = [("", key, x, y) for key, x, y in run]
    added = [f"(run) {key}" for key in added]
    modes_a, modes_b = a.get("modes", {}), b.get("modes", {})
    for mode in sorted(set(modes_a) | set(modes_b)):
        if mode not in modes_a or mode not in modes_b:
            found.append(
                (mode, "(the mode)", "run", MISSING)
                if mode in modes_a
                else (mode, "(the mode)", MISSING, "run")
            )
            continue
        inner, more = _compared("", modes_a[mode], modes_b[mode])
        found += [(mode, key, x, y) for key, x, y in inner]
        added += [f"{mode} {key}" for key in more]
    return found, added


def differences(before: dict, after: dict) -> list[tuple[str, str, object, object]]:
    """(mode or "", key, before, after) for every entry that differs (:func:`compare`)."""
    return compare(before, after)[0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before")
    parser.add_argument("after")
    args = parser.parse_args()
    with open(args.before) as a, open(args.after) as b:
        found, added = compare(json.load(a), json.load(b))
    for mode, key, x, y in found:
        print(f"{mode or '(run)'} {key}: {x!r} -> {y!r}")
    if added:
        print(f"added in {args.after} (not compared): {', '.join(added)}")
    if not found:
        print("identical (wall-clock timings excluded)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
