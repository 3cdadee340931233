"""Per-period cost of the core library, back to back, on one smooth trajectory.

Prints a markdown table of median and p99 times [us] for: C(phi), the estimator
update, the control law (incl. pinocchio A, B), pinv allocation, QP allocation
(daqp and osqp) and the whole control period (estimator + law + QP daqp).

    python -m bench.bench_core [--samples 5000]

Timings on shared 2-core machines are noisy: compare rows of the same run.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from allocator import (
    Allocator,
    ComputedTorqueLaw,
    Controller,
    Gains,
    Reference,
    SlipEstimator,
    load_vehicle,
)

ROOT = Path(__file__).resolve().parents[1]


def frames(vehicle, samples: int, seed: int = 1):
    """Encoder frames along a sine path with casters following the motion; wheel 1
    slips intermittently (roll and steer)."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    out = []
    q = np.zeros(8)
    for k in range(samples):
        t = k * dt
        twist = np.array([0.2, 0.1 * np.cos(0.5 * t), 0.05 * np.sin(0.3 * t)])
        qdot = vehicle.kinematics.jacobian(q[1::2]) @ twist
        if (k // 500) % 2:
            qdot[0:2] += np.array([1.5, 0.4]) * rng.uniform(0.5, 1.0)
        q = q + qdot * dt
        out.append((q.copy(), qdot + rng.normal(size=8) * 0.01, twist))
    return out


def measure(fn, inputs) -> np.ndarray:
    times = np.empty(len(inputs))
    for i, args in enumerate(inputs):
        start = time.perf_counter()
        fn(*args)
        times[i] = time.perf_counter() - start
    return times * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=5000)
    args = parser.parse_args()
    vehicle = load_vehicle(ROOT / "configs" / "vehicles" / "paper-4pcv.toml")
    data = frames(vehicle, args.samples)
    estimator = SlipEstimator(vehicle)
    law = ComputedTorqueLaw(vehicle, Gains())
    pinv = Allocator(vehicle, mode="pinv")
    qp_daqp = Allocator(vehicle, mode="qp", solver="daqp")
    qp_osqp = Allocator(vehicle, mode="qp", solver="osqp")
    ref = Reference(np.zeros(3), np.array([0.2, 0.0, 0.0]), np.zeros(3))
    dt = 1e-3

    estimates = [estimator.update(q, qdot, dt) for q, qdot, _ in data]
    controls = [
        law.compute(ref, e.pose, e.twist, q[1::2], qdot)
        for e, (q, qdot, _) in zip(estimates, data, strict=False)
    ]
    requests = [
        (c.wrench, q[1::2], e.slip)
        for c, e, (q, _, _) in zip(controls, estimates, data, strict=False)
    ]
    qp_osqp.allocate(*requests[0])  # workspace setup happens once, outside the loop

    controller = Controller(vehicle, mode="qp", solver="daqp")

    def period(q, qdot):
        return controller.step(q, qdot, dt, ref)

    estimator.reset()

    unit = np.ones(3)
    rows = [
        (
            "reference: one numpy op (`x + x`, x of shape (3,))",
            measure(np.add, [(unit, unit)] * len(data)),
        ),
        (
            "C(phi) (`vehicle.kinematics.jacobian`)",
            measure(vehicle.kinematics.jacobian, [(q[1::2],) for q, _, _ in data]),
        ),
        ("estimator update", measure(estimator.update, [(q, qdot, dt) for q, qdot, _ in data])),
        (
            "control law (A, B from pinocchio)",
            measure(
                law.compute,
                [
                    (ref, e.pose, e.twist, q[1::2], qdot)
                    for e, (q, qdot, _) in zip(estimates, data, strict=False)
                ],
            ),
        ),
        ("pinv allocate", measure(pinv.allocate, requests)),
        ("qp allocate, daqp", measure(qp_daqp.allocate, requests)),
        ("qp allocate, osqp", measure(qp_osqp.allocate, requests)),
        (
            "**control period: `Controller.step`, qp/daqp**",
            measure(period, [(q, qdot) for q, qdot, _ in data]),
        ),
    ]
    statuses = {}
    for request in requests:
        status = qp_daqp.allocate(*request).status
        statuses[status] = statuses.get(status, 0) + 1
    print(
        f"# core per-period cost: {args.samples} samples back to back, "
        f"Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}"
    )
    print(f"# qp statuses on this trajectory: {statuses}")
    print("| step | median [us] | p99 [us] | median in numpy ops |")
    print("|---|---:|---:|---:|")
    unit_us = np.median(rows[0][1])
    for name, times in rows:
        print(
            f"| {name} | {np.median(times):.1f} | {np.percentile(times, 99):.1f} | "
            f"{np.median(times) / unit_us:.0f} |"
        )


if __name__ == "__main__":
    main()
