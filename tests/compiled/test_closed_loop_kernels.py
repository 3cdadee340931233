"""The compiled kernels on recorded closed-loop frames: the paper's scenario in the DART
plant, every mode, 5 s each (20,000 frames in all).

The numpy Controller closes the loop; beside it, a chain of compiled kernels (estimator
-> law -> pinv allocation, or QP build -> daqp) is fed the same encoder frames and its
own estimates, and must reproduce the numpy period: the same subset every frame,
twist, slip, wrench and torques within 1e-9.
"""

from __future__ import annotations

import dataclasses
import importlib
import math

import daqp
import numpy as np
import pytest

from allocator import _core

from .helpers import ROOT, EstimatorBuffers

FRAMES_PER_MODE = 5000
TOL = 1e-9


def _experiment_api():
    """load_experiment and run_mode of the pcv_sim package (the module may move)."""
    for name in ("pcv_sim.experiment", "pcv_sim.experiments", "pcv_sim.experiments.experiment"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        if hasattr(module, "load_experiment") and hasattr(module, "run_mode"):
            return module.load_experiment, module.run_mode
    raise ImportError("pcv_sim: no module with load_experiment and run_mode")


class CompiledChain:
    """One control period from compiled kernels, run beside the numpy Controller."""

    def __init__(self, experiment, mode):
        settings, vehicle = experiment.settings, experiment.vehicle
        start = tuple(experiment.trajectory.start_pose)
        self.vehicle, self.mode = vehicle, mode
        self.estimator = _core.Estimator(vehicle, settings.estimator, start)
        self.naive_pose = np.array(start, dtype=float)
        self.law = _core.Law(vehicle, settings.gains, settings.friction_compensation)
        gain = (0.0, 0.0) if mode in ("naive", "pd") else settings.allocator.null_space_gain
        self.pinv = _core.Pinv(vehicle, gain)
        self.qp = _core.QpBuilder(vehicle, settings.allocator.weights, settings.allocator.mu)
        self.est = EstimatorBuffers()
        self.wrench, self.ff = np.empty(3), np.empty(8)
        self.accel, self.error = np.empty(3), np.empty(3)
        self.torques = np.empty(8)
        rows, bounds = self.qp.rows, self.qp.bounds
        self.H, self.f, self.A = np.empty((8, 8)), np.empty(8), np.empty((rows, 8))
        self.bupper, self.blower = np.empty(bounds), np.empty(bounds)
        self.sense = np.empty(bounds, dtype=np.int32)
        self.torque_prev = np.zeros(8)
        self.zero_slip = np.zeros(8)

    def step(self, q, qdot, dt, reference):
        est = self.est
        est.run(self.estimator, q, qdot, dt)
        _integrate_pose(self.naive_pose, est.twist_naive, dt)
        if self.mode == "naive":
            twist, pose = est.twist_naive, self.naive_pose
        else:
            twist, pose = est.twist, est.pose
        steer = np.ascontiguousarray(q[1::2])
        self.law.compute(
            reference.pose,
            reference.velocity,
            reference.acceleration,
            pose,
            twist,
            steer,
            qdot,
            self.wrench,
            self.ff,
            self.accel,
            self.error,
        )
        slip = est.slip if self.mode in ("pinv", "qp") else self.zero_slip
        status = "ok"
        if self.mode != "qp":
            status = (
                "saturated"
                if self.pinv.allocate(est.jacobian, self.wrench, slip, self.ff, self.torques)
                else "ok"
            )
        else:
            self.qp.build(
                est.jacobian,
                self.wrench,
                slip,
                self.vehicle.normal_load_static,
                self.torque_prev,
                self.ff,
                self.H,
                self.f,
                self.A,
                self.bupper,
                self.blower,
                self.sense,
            )
            x, _, exitflag, _ = daqp.solve(
                self.H, self.f, self.A, self.bupper, self.blower, self.sense
            )
            if exitflag != 1:
                return "fallback"
            limits = self.vehicle.torque_max
            np.minimum(np.maximum(np.asarray(x) + self.ff, -limits), limits, out=self.torques)
            status = "optimal"
        self.torque_prev = self.torques - self.ff
        return status


def _integrate_pose(pose, twist, dt):
    """The estimator's dead reckoning (midpoint heading), for the naive mode's pose."""
    vx, vy, wz = twist.tolist()
    heading = pose[2] + 0.5 * wz * dt
    c, s = math.cos(heading), math.sin(heading)
    pose[0] += (c * vx - s * vy) * dt
    pose[1] += (s * vx + c * vy) * dt
    pose[2] += wz * dt


@pytest.fixture(scope="module")
def experiment():
    load_experiment, _ = _experiment_api()
    loaded = load_experiment(ROOT / "configs" / "paper.toml")
    # run_mode's Controller is the numpy reference (the default backend is the compiled one);
    # the chain has no friction estimate, so none of its wheels is distrusted (eq. N8: the
    # fused period's test, test_controller_closed_loop.py, covers the distrust)
    friction = dataclasses.replace(loaded.settings.friction, distrust_below=0.0)
    return dataclasses.replace(
        loaded,
        duration=FRAMES_PER_MODE * loaded.plant_config.control_period,
        settings=dataclasses.replace(loaded.settings, backend="numpy", friction=friction),
    )


@pytest.mark.parametrize("mode", ["naive", "pd", "pinv", "qp"])
def test_compiled_chain_reproduces_the_numpy_period(experiment, mode):
    _, run_mode = _experiment_api()
    chain = CompiledChain(experiment, mode)
    period = experiment.plant_config.control_period
    worst = dict(
        twist=0.0, twist_naive=0.0, slip=0.0, pose=0.0, wrench=0.0, feedforward=0.0, torques=0.0
    )
    mismatched, frames, slipping = [], [0], [0]
    statuses = {}

    def on_step(k, frame, out, next_frame, truth):
        frames[0] += 1
        reference = experiment.trajectory.reference(k * period)
        status = chain.step(frame.positions, frame.rates, period, reference)
        statuses[status] = statuses.get(status, 0) + 1
        est, e = chain.est, out.estimate
        if not np.array_equal(est.subset, e.subset):
            mismatched.append(k)
        slipping[0] += bool(np.abs(e.slip).max() > 0.05)
        for key, mine, theirs in (
            ("twist", est.twist, e.twist),
            ("twist_naive", est.twist_naive, e.twist_naive),
            ("slip", est.slip, e.slip),
            ("pose", est.pose, e.pose),
            ("wrench", chain.wrench, out.control.wrench),
            ("feedforward", chain.ff, out.control.feedforward),
        ):
            worst[key] = max(worst[key], float(np.abs(mine - theirs).max()))
        if status != "fallback" and not out.allocation.status.is_fallback:
            worst["torques"] = max(
                worst["torques"], float(np.abs(chain.torques - out.torques).max())
            )
            assert (status == "saturated") == (out.allocation.status == "saturated"), k

    run_mode(experiment, mode, on_step=on_step)
    print(mode, statuses, {key: f"{value:.1e}" for key, value in worst.items()})
    assert frames[0] == FRAMES_PER_MODE
    assert mismatched == [], f"subset differs at frames {mismatched[:10]}"
    assert all(value <= TOL for value in worst.values()), worst
    assert statuses.get("fallback", 0) == 0, statuses
    assert slipping[0] > 100  # wheel 1 slips in this scenario
