"""Bad-input classes and torque-limit violations, measured through the real API.

    python3 -m bench.reliability_inputs [--allocations 20000] [--periods 4000] [--seed 1]
                                        [--cases-only]

1. Runs every case of tests/helpers/bad_inputs.py (wrong sizes, NaN/inf, out-of-range
   values, wrong types, unknown modes and backends, trajectories beyond the
   vehicle's limits, bad config files) and counts per class: tried, rejected with
   the expected typed error naming the argument or key, accepted (a gap), crashed
   (another exception type).
2. Allocates random extreme requests (wrenches, steering angles, slip ratios up to
   the largest float, subnormals, motor limits 1e-3..1e4 N m, friction 1e-3..10,
   normal loads 0..1e7 N, feedforward) in every allocation variant (pinv, plain
   pinv, qp with daqp and osqp, hard equality, zero time budget, solver iteration
   limits) and runs Controller.step on random frames in the four modes; counts
   torques that are non-finite or beyond a motor limit, and the fallbacks.

Prints the markdown tables of docs/reliability.md; exits 1 on any gap, crash or
violation.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from allocator import Allocator, Controller, Reference
from allocator.control.modes import CONTROLLER_MODES
from allocator.errors import PcvError
from tests.helpers import bad_inputs

ROOT = Path(__file__).resolve().parents[1]

BIG = np.finfo(float).max


def run_cases() -> tuple[dict, list]:
    """Per class: Counter of outcomes; and the cases that were not rejected as expected."""
    table = {klass: Counter() for klass in bad_inputs.CLASSES}
    problems = []
    for case in bad_inputs.CASES:
        outcome = "accepted"
        try:
            case.call()
        except case.error as exc:
            outcome = (
                "rejected" if isinstance(exc, PcvError) and case.names in str(exc) else "unnamed"
            )
        except PcvError:
            outcome = "wrong type"
        except Exception:
            outcome = "crashed"
        table[case.klass][outcome] += 1
        if outcome != "rejected":
            problems.append((case, outcome))
    return table, problems


def extreme(rng, size: int, scale: float) -> np.ndarray:
    """Entries drawn from: ordinary (normal * scale), huge (up to the largest float),
    tiny (subnormal), exact specials."""
    kind = rng.choice(4, size, p=[0.55, 0.15, 0.15, 0.15])
    values = rng.normal(size=size) * scale
    values = np.where(kind == 1, rng.uniform(-1, 1, size) * BIG, values)
    values = np.where(kind == 2, rng.uniform(-1, 1, size) * 1e-310, values)
    specials = np.array([0.0, BIG, -BIG, 5e-324, 1e154, -1e154])
    return np.where(kind == 3, specials[rng.integers(0, len(specials), size)], values)


def safe(torques, limits) -> bool:
    return bool(np.isfinite(torques).all() and np.all(np.abs(torques) <= limits))


def run_allocations(count: int, rng) -> tuple[dict, int]:
    """Per variant: Counter of statuses and violations; total violations."""
    from tests.allocation.test_safety import VARIANTS  # every allocation variant and fallback path

    table, violations = {}, 0
    per_variant = max(1, count // len(VARIANTS))
    for name, (mode, solver, config) in VARIANTS.items():
        statuses = Counter()
        for k in range(per_variant):
            if k % 50 == 0:  # a new vehicle, friction and allocator every 50 requests
                limits = (
                    rng.choice([1e-3, 20.0, 1e4])
                    if rng.random() < 0.3
                    else 10 ** rng.uniform(-3, 4, 2)
                )
                roll, steer = np.broadcast_to(limits, (2,))
                vehicle = dataclasses.replace(
                    bad_inputs.VEHICLE, roll_torque_max=float(roll), steer_torque_max=float(steer)
                )
                mu = float(10 ** rng.uniform(-3, 1))
                allocator = Allocator(vehicle, mode, solver, dataclasses.replace(config, mu=mu))
            loads = None if rng.random() < 0.5 else rng.choice([0.0, 1e-300, 1e3, 1e7], 4)
            feedforward = None if rng.random() < 0.5 else extreme(rng, 8, 1.0)
            result = allocator.allocate(
                extreme(rng, 3, 300.0),
                extreme(rng, 4, 3.0),
                extreme(rng, 8, 0.5),
                loads,
                feedforward,
            )
            statuses[result.status] += 1
            if not safe(result.torques, vehicle.torque_max):
                statuses["VIOLATION"] += 1
                violations += 1
        table[name] = statuses
    return table, violations


def run_periods(count: int, rng) -> tuple[dict, int]:
    """Controller.step on random accepted frames and references, per mode."""
    from allocator.control.controller import MAX_JOINT_RATE
    from allocator.validation import MAX_PERIOD, MIN_PERIOD

    table, violations = {}, 0
    for mode in CONTROLLER_MODES:
        controller, statuses = Controller(bad_inputs.VEHICLE, mode), Counter()
        for k in range(max(1, count // len(CONTROLLER_MODES))):
            if k % 20 == 0:
                controller.reset(rng.uniform(-1e6, 1e6, 3))
            q = rng.uniform(-1e6, 1e6, 8) if rng.random() < 0.3 else rng.normal(size=8)
            qdot = rng.uniform(-MAX_JOINT_RATE, MAX_JOINT_RATE, 8) * rng.choice([1e-4, 1e-2, 1.0])
            dt = float(np.clip(10 ** rng.uniform(-9, 3.5), MIN_PERIOD, MAX_PERIOD))
            if rng.random() < 0.5:  # an ordinary reference near the pose, or extreme entries
                reference = Reference(
                    controller.estimator.pose + rng.normal(size=3) * 0.05,
                    rng.normal(size=3) * 0.3,
                    rng.normal(size=3),
                )
            else:
                reference = Reference(*(extreme(rng, 3, 1.0) for _ in range(3)))
            out = controller.step(q, qdot, dt, reference)
            statuses[out.allocation.status] += 1
            if not safe(out.torques, bad_inputs.VEHICLE.torque_max):
                statuses["VIOLATION"] += 1
                violations += 1
        table[mode] = statuses
    return table, violations


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--allocations", type=int, default=20000, help="random allocation requests")
    parser.add_argument("--periods", type=int, default=4000, help="random controller periods")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--cases-only",
        action="store_true",
        help="only the bad-input table (also runs on a tree before this script)",
    )
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings from extreme values
    rng = np.random.default_rng(args.seed)

    table, problems = run_cases()
    print(
        "| bad-input class | tried | rejected, typed error naming it | other typed error "
        "| accepted | crashed |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    total = Counter()
    for klass, outcomes in [*table.items(), ("**all**", total)]:
        total.update(outcomes if klass != "**all**" else {})
        other = outcomes["wrong type"] + outcomes["unnamed"]
        print(
            f"| {klass} | {sum(outcomes.values())} | {outcomes['rejected']} | {other} | "
            f"{outcomes['accepted']} | {outcomes['crashed']} |"
        )
    for case, outcome in problems:
        print(f"  NOT REJECTED AS EXPECTED ({outcome}): {case.klass}: {case.label}")

    if args.cases_only:
        return 1 if problems else 0
    start = time.perf_counter()
    allocations, violations_a = run_allocations(args.allocations, rng)
    periods, violations_p = run_periods(args.periods, rng)
    print(f"\ntorque-limit check, seed {args.seed} ({time.perf_counter() - start:.0f} s):\n")
    print("| variant | requests | torque-limit violations | statuses |")
    print("|---|---:|---:|---|")
    for name, statuses in {
        **allocations,
        **{f"Controller.step {m}": s for m, s in periods.items()},
    }.items():
        shown = ", ".join(f"{s} {n}" for s, n in sorted(statuses.items()) if s != "VIOLATION")
        print(
            f"| {name} | {sum(n for s, n in statuses.items() if s != 'VIOLATION')} | "
            f"{statuses['VIOLATION']} | {shown} |"
        )
    requests = sum(
        sum(n for s, n in st.items() if s != "VIOLATION")
        for st in [*allocations.values(), *periods.values()]
    )
    print(f"| **all** | {requests} | {violations_a + violations_p} | |")
    return 1 if problems or violations_a or violations_p else 0


if __name__ == "__main__":
    sys.exit(main())
