"""Shared pieces of the compiled-core tests: the vehicle, output buffers, comparisons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allocator import _core, load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE_FILE = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"


def paper_vehicle():
    return load_vehicle(VEHICLE_FILE)


class EstimatorBuffers:
    """Preallocated outputs of ``_core.Estimator.estimate``."""

    def __init__(self):
        self.twist, self.twist_naive, self.pose = np.empty(3), np.empty(3), np.empty(3)
        self.slip, self.pred = np.empty(8), np.empty(8)
        self.subset = np.empty(8, dtype=bool)
        self.jacobian = np.empty((8, 3))
        self.info = np.empty(3)

    def run(self, estimator, q, qdot, dt, integrate=True) -> int:
        return estimator.estimate(q, qdot, dt, integrate, self.twist, self.twist_naive, self.pose,
                                  self.slip, self.subset, self.pred, self.jacobian, self.info)


class EstimatorComparison:
    """Feeds the same frames to the numpy SlipEstimator and the compiled one and keeps
    the worst differences (absolute) and the frames whose chosen subset differs."""

    FIELDS = ("twist", "twist_naive", "slip", "pose", "joint_rate_pred", "jacobian", "variance",
              "noise_variance")

    def __init__(self, numpy_estimator, compiled_estimator):
        self.numpy, self.compiled = numpy_estimator, compiled_estimator
        self.out = EstimatorBuffers()
        self.masks = _core.Estimator.subset_masks()
        self.worst = dict.fromkeys(self.FIELDS, 0.0)
        self.subset_mismatch: list[int] = []
        self.consensus_mismatch: list[int] = []
        self.index_mismatch: list[int] = []
        self.sizes = np.zeros(9, dtype=int)
        self.failed_consensus = 0
        self.frames = 0

    def step(self, q, qdot, dt):
        e = self.numpy.estimate(q, qdot, dt, integrate=True)
        o = self.out
        index = o.run(self.compiled, q, qdot, dt)
        k = self.frames
        self.frames += 1
        if not np.array_equal(o.subset, e.subset):
            self.subset_mismatch.append(k)
        if not np.array_equal(self.masks[index], o.subset):
            self.index_mismatch.append(k)
        if bool(o.info[2]) != e.consensus:
            self.consensus_mismatch.append(k)
        self.sizes[e.subset_size] += 1
        self.failed_consensus += not e.consensus
        pairs = (("twist", o.twist, e.twist), ("twist_naive", o.twist_naive, e.twist_naive),
                 ("slip", o.slip, e.slip), ("pose", o.pose, e.pose),
                 ("joint_rate_pred", o.pred, e.joint_rate_pred), ("jacobian", o.jacobian, e.jacobian))
        for name, mine, ref in pairs:
            diff = float(np.abs(mine - ref).max())
            if not diff <= self.worst[name]:  # NaN sticks
                self.worst[name] = diff
        for name, mine, ref in (("variance", o.info[0], e.variance),
                                ("noise_variance", o.info[1], e.noise_variance)):
            diff = abs(mine - ref)
            if not diff <= self.worst[name]:
                self.worst[name] = diff
        return e
