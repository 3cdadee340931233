"""Compiled kernels (allocator._core, C++) against their numpy counterparts, one run.

Prints a markdown table: p50 and p99 [us] of each kernel and of the numpy code it
replaces, on the same inputs back to back, and the ratios compiled / numpy:

* estimator update: ``SlipEstimator.estimate(q, qdot, dt, integrate=True)`` vs
  ``_core.Estimator.estimate`` (preallocated outputs);
* reduced dynamics A, B: ``ReducedDynamics.compute`` (pinocchio) vs ``_core.Dynamics``
  (closed form);
* control law: ``ComputedTorqueLaw._compute`` (the Controller's unchecked call) vs
  ``_core.Law.compute``;
* pinv allocation: ``Allocator._allocate`` (pinv mode) vs ``_core.Pinv.allocate``;
* QP build: ``AllocationQp.build`` vs ``_core.QpBuilder.build`` (which also lays out
  daqp's arrays); QP build + ``daqp.solve``: the numpy build + ``DaqpBackend.solve`` vs the
  compiled build + ``daqp.solve`` on its arrays;
* a control period, qp/daqp: the numpy ``Controller.step`` vs the compiled kernels chained
  from Python (estimator, law, QP build, daqp, clip), for orientation only: the compiled
  Controller runs them as one C++ call (bench/bench_controller.py).

    python -m bench.bench_compiled_kernels [--samples 5000]

Frames: a smooth path with the casters following it, positions quantized to encoder
counts, rates from count differences, wheel 1 slipping every other half second.
Timings on shared 2-core machines are noisy: compare rows and ratios of the same run.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import daqp
import numpy as np

from allocator import (
    Allocator,
    ComputedTorqueLaw,
    Controller,
    Gains,
    ReducedDynamics,
    Reference,
    SlipEstimator,
    _core,
    load_vehicle,
)

ROOT = Path(__file__).resolve().parents[1]
DT = 1e-3
WARMUP = 200


def frames(vehicle, samples: int, seed: int = 1):
    """(q, qdot) per frame."""
    rng = np.random.default_rng(seed)
    tick = 2.0 * np.pi / vehicle.counts_per_rev
    angle = np.zeros(8)
    angle[1::2] = rng.uniform(-np.pi, np.pi, 4)
    counts = np.round(angle / tick)
    out = []
    for k in range(samples + WARMUP):
        t = k * DT
        twist = np.array([0.2, 0.1 * np.cos(0.5 * t), 0.05 * np.sin(0.3 * t)])
        rate = vehicle.kinematics.jacobian(angle[1::2]) @ twist
        if (k // 500) % 2:
            rate[0:2] += np.array([1.5, 0.4]) * rng.uniform(0.5, 1.0)
        angle = angle + rate * DT
        new = np.round(angle / tick)
        out.append((new * tick, (new - counts) * tick / DT))
        counts = new
    return out


def measure(fn, inputs) -> np.ndarray:
    """Per-call times [us] of fn(*args) over inputs, the first WARMUP calls dropped."""
    times = np.empty(len(inputs))
    clock = time.perf_counter
    for i, args in enumerate(inputs):
        start = clock()
        fn(*args)
        times[i] = clock() - start
    return times[WARMUP:] * 1e6


class CompiledPeriod:
    """The kernels chained from Python: what a compiled backend would run per period."""

    def __init__(self, vehicle, reference):
        self.vehicle, self.reference = vehicle, reference
        self.estimator = _core.Estimator(vehicle)
        self.law = _core.Law(vehicle, Gains())
        self.qp = _core.QpBuilder(vehicle)
        self.twist, self.naive, self.pose = np.empty(3), np.empty(3), np.empty(3)
        self.slip, self.pred, self.subset = np.empty(8), np.empty(8), np.empty(8, dtype=bool)
        self.jac, self.info = np.empty((8, 3)), np.empty(3)
        self.wrench, self.ff, self.accel, self.error = (
            np.empty(3),
            np.empty(8),
            np.empty(3),
            np.empty(3),
        )
        self.H, self.f, self.A = np.empty((8, 8)), np.empty(8), np.empty((self.qp.rows, 8))
        self.bupper, self.blower = np.empty(self.qp.bounds), np.empty(self.qp.bounds)
        self.sense = np.empty(self.qp.bounds, dtype=np.int32)
        self.prev, self.torques = np.zeros(8), np.empty(8)
        self.limits, self.minus_limits = vehicle.torque_max, -vehicle.torque_max
        self.load = vehicle.normal_load_static

    def step(self, q, qdot):
        self.estimator.estimate(
            q,
            qdot,
            DT,
            True,
            self.twist,
            self.naive,
            self.pose,
            self.slip,
            self.subset,
            self.pred,
            self.jac,
            self.info,
        )
        ref = self.reference
        self.law.compute(
            ref.pose,
            ref.velocity,
            ref.acceleration,
            self.pose,
            self.twist,
            q[1::2].copy(),
            qdot,
            self.wrench,
            self.ff,
            self.accel,
            self.error,
        )
        self.qp.build(
            self.jac,
            self.wrench,
            self.slip,
            self.load,
            self.prev,
            self.ff,
            self.H,
            self.f,
            self.A,
            self.bupper,
            self.blower,
            self.sense,
        )
        x = daqp.solve(self.H, self.f, self.A, self.bupper, self.blower, self.sense)[0]
        np.add(x, self.ff, out=self.torques)
        np.clip(self.torques, self.minus_limits, self.limits, out=self.torques)
        np.subtract(self.torques, self.ff, out=self.prev)
        return self.torques


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=5000)
    args = parser.parse_args()
    vehicle = load_vehicle(ROOT / "configs" / "vehicles" / "paper-4pcv.toml")
    data = frames(vehicle, args.samples)
    ref = Reference(np.zeros(3), np.array([0.2, 0.0, 0.0]), np.zeros(3))

    # inputs of the later stages, from the numpy path along the same frames
    estimator = SlipEstimator(vehicle)
    estimates = [estimator.estimate(q, qdot, DT, integrate=True) for q, qdot in data]
    law = ComputedTorqueLaw(vehicle, Gains())
    law_call = getattr(law, "_compute", law.compute)
    law_inputs = [
        (ref, e.pose, e.twist, q[1::2].copy(), qdot)
        for e, (q, qdot) in zip(estimates, data, strict=False)
    ]
    controls = [law_call(*a) for a in law_inputs]
    load = vehicle.normal_load_static
    pinv = Allocator(vehicle, mode="pinv")
    pinv_call = getattr(pinv, "_allocate", None)
    if pinv_call is None:

        def pinv_call(wrench, steer, slip, normal_load, jac, feedforward):
            return pinv.allocate(wrench, steer, slip, normal_load, feedforward)

    alloc_inputs = [
        (c.wrench, q[1::2].copy(), e.slip, load, e.jacobian, c.feedforward)
        for c, e, (q, _) in zip(controls, estimates, data, strict=False)
    ]
    qp = Allocator(vehicle, mode="qp", solver="daqp")
    prev = np.zeros(8)
    qp_inputs = [(jac, wrench, slip, nl, prev, ff) for wrench, _, slip, nl, jac, ff in alloc_inputs]

    # compiled kernels and their preallocated outputs
    c_est = _core.Estimator(vehicle)
    o3a, o3b, o3c, o8a, o8b = np.empty(3), np.empty(3), np.empty(3), np.empty(8), np.empty(8)
    osub, ojac, oinfo = np.empty(8, dtype=bool), np.empty((8, 3)), np.empty(3)
    c_dyn, A, B = _core.Dynamics(vehicle), np.empty((3, 3)), np.empty(3)
    c_law = _core.Law(vehicle, Gains())
    ow, off, oacc, oerr = np.empty(3), np.empty(8), np.empty(3), np.empty(3)
    c_pinv, otau = _core.Pinv(vehicle), np.empty(8)
    c_qp = _core.QpBuilder(vehicle)
    H, f, Aq = np.empty((8, 8)), np.empty(8), np.empty((c_qp.rows, 8))
    bu, bl, sense = (
        np.empty(c_qp.bounds),
        np.empty(c_qp.bounds),
        np.empty(c_qp.bounds, dtype=np.int32),
    )

    def c_estimate(q, qdot):
        c_est.estimate(q, qdot, DT, True, o3a, o3b, o3c, o8a, osub, o8b, ojac, oinfo)

    def c_law_call(r, pose, twist, steer, qdot):
        c_law.compute(
            r.pose, r.velocity, r.acceleration, pose, twist, steer, qdot, ow, off, oacc, oerr
        )

    def c_pinv_call(wrench, steer, slip, nl, jac, ff):
        c_pinv.allocate(jac, wrench, slip, ff, otau)

    def c_build(jac, wrench, slip, nl, prev, ff):
        c_qp.build(jac, wrench, slip, nl, prev, ff, H, f, Aq, bu, bl, sense)

    def np_build_solve(*a):
        qp.backend.solve(qp.qp.build(*a))

    def c_build_solve(*a):
        c_build(*a)
        daqp.solve(H, f, Aq, bu, bl, sense)

    estimator.reset()
    controller = Controller(vehicle, mode="qp", solver="daqp", backend="numpy")
    period = CompiledPeriod(vehicle, ref)
    unit = np.ones(3)
    frame_args = [(q, qdot) for q, qdot in data]
    dyn = ReducedDynamics(vehicle)
    dyn_inputs = [(q[1::2].copy(), e.twist) for e, (q, _) in zip(estimates, data, strict=False)]

    rows = [
        (
            "estimator update",
            measure(lambda q, qd: estimator.estimate(q, qd, DT, integrate=True), frame_args),
            measure(c_estimate, frame_args),
        ),
        (
            "reduced dynamics A, B",
            measure(dyn.compute, dyn_inputs),
            measure(lambda s, t: c_dyn.compute(s, t, A, B), dyn_inputs),
        ),
        (
            "control law (F, feedforward)",
            measure(law_call, law_inputs),
            measure(c_law_call, law_inputs),
        ),
        ("pinv allocation", measure(pinv_call, alloc_inputs), measure(c_pinv_call, alloc_inputs)),
        (
            "QP build (compiled: + daqp's arrays)",
            measure(qp.qp.build, qp_inputs),
            measure(c_build, qp_inputs),
        ),
        (
            "QP build + daqp.solve",
            measure(np_build_solve, qp_inputs),
            measure(c_build_solve, qp_inputs),
        ),
        (
            "control period qp/daqp (`Controller.step` vs kernels chained in Python)",
            measure(lambda q, qd: controller.step(q, qd, DT, ref), frame_args),
            measure(period.step, frame_args),
        ),
    ]
    unit_us = float(np.median(measure(np.add, [(unit, unit)] * len(data))))
    print(
        f"# compiled kernels vs numpy: {args.samples} samples back to back, Python "
        f"{platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"one numpy op (`x + x`, x (3,)) = {unit_us:.2f} us"
    )
    print(
        "| kernel | numpy p50 [us] | numpy p99 [us] | compiled p50 [us] | compiled p99 [us] "
        "| ratio p50 | ratio p99 |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, ref_times, times in rows:
        p50n, p99n = np.median(ref_times), np.percentile(ref_times, 99)
        p50c, p99c = np.median(times), np.percentile(times, 99)
        print(
            f"| {name} | {p50n:.1f} | {p99n:.1f} | {p50c:.2f} | {p99c:.2f} | {p50c / p50n:.3f} "
            f"| {p99c / p99n:.3f} |"
        )


if __name__ == "__main__":
    main()
