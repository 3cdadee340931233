"""Shared pieces of the compiled-core tests: the vehicle, output buffers, comparisons."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from allocator import _core, load_vehicle
from tests.helpers import ROOT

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
        return estimator.estimate(
            q,
            qdot,
            dt,
            integrate,
            self.twist,
            self.twist_naive,
            self.pose,
            self.slip,
            self.subset,
            self.pred,
            self.jacobian,
            self.info,
        )


class EstimatorComparison:
    """Feeds the same frames to the numpy SlipEstimator and the compiled one and keeps
    the worst differences (absolute) and the frames whose chosen subset differs."""

    FIELDS = (
        "twist",
        "twist_naive",
        "slip",
        "pose",
        "joint_rate_pred",
        "jacobian",
        "variance",
        "noise_variance",
    )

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
        pairs = (
            ("twist", o.twist, e.twist),
            ("twist_naive", o.twist_naive, e.twist_naive),
            ("slip", o.slip, e.slip),
            ("pose", o.pose, e.pose),
            ("joint_rate_pred", o.pred, e.joint_rate_pred),
            ("jacobian", o.jacobian, e.jacobian),
        )
        for name, mine, ref in pairs:
            diff = float(np.abs(mine - ref).max())
            if not diff <= self.worst[name]:  # NaN sticks
                self.worst[name] = diff
        for name, mine, ref in (
            ("variance", o.info[0], e.variance),
            ("noise_variance", o.info[1], e.noise_variance),
        ):
            diff = abs(mine - ref)
            if not diff <= self.worst[name]:
                self.worst[name] = diff
        return e


def relative_difference(mine: np.ndarray, theirs: np.ndarray) -> float:
    """Largest entry difference of two arrays of the same shape over the larger of 1 and
    the reference's largest finite entry; infinite entries must be equal (then 0), a
    shape or non-finite pattern mismatch gives inf."""
    mine, theirs = np.asarray(mine), np.asarray(theirs)
    if mine.shape != theirs.shape:
        return np.inf
    finite = np.isfinite(theirs)
    if not np.array_equal(finite, np.isfinite(mine)) or not np.array_equal(
        mine[~finite], theirs[~finite]
    ):
        return np.inf
    scale = max(1.0, float(np.abs(theirs[finite]).max(initial=0.0)))
    return float(np.abs(mine[finite] - theirs[finite]).max(initial=0.0)) / scale


def same_types(mine, theirs, path: str = "out") -> list[str]:
    """Where two results differ in type (recursively through named tuples; arrays by
    dtype and shape): a list of dotted paths, empty if none."""
    if type(mine) is not type(theirs):
        return [f"{path}: {type(mine).__name__} != {type(theirs).__name__}"]
    if isinstance(mine, np.ndarray):
        if mine.dtype != theirs.dtype or mine.shape != theirs.shape:
            return [f"{path}: {mine.dtype}{mine.shape} != {theirs.dtype}{theirs.shape}"]
        return []
    if isinstance(mine, tuple) and hasattr(mine, "_fields"):
        return [
            d
            for name in mine._fields
            for d in same_types(getattr(mine, name), getattr(theirs, name), f"{path}.{name}")
        ]
    return []


class PeriodComparison:
    """Worst absolute differences between the PeriodOutputs of two controllers over a
    run, and the periods where what must be equal is not (subset, status, ...)."""

    ARRAYS: ClassVar[dict] = {
        "torques": lambda o: o.torques,
        "pose": lambda o: o.pose,
        "twist": lambda o: o.twist,
        "estimate.twist": lambda o: o.estimate.twist,
        "estimate.twist_naive": lambda o: o.estimate.twist_naive,
        "estimate.pose": lambda o: o.estimate.pose,
        "slip": lambda o: o.estimate.slip,
        "joint_rate_pred": lambda o: o.estimate.joint_rate_pred,
        "jacobian": lambda o: o.estimate.jacobian,
        "wrench": lambda o: o.control.wrench,
        "feedforward": lambda o: o.control.feedforward,
        "acceleration_body": lambda o: o.control.acceleration_body,
        "pose_error": lambda o: o.control.pose_error,
        "friction.mu": lambda o: o.friction.mu,
        "friction.measured": lambda o: o.friction.measured,
        "friction.contact_force": lambda o: o.friction.contact_force,
        "friction.normal_load": lambda o: o.friction.normal_load,
    }
    SCALARS: ClassVar[dict] = {
        "variance": lambda o: o.estimate.variance,
        "noise_variance": lambda o: o.estimate.noise_variance,
        "residual": lambda o: o.allocation.residual,
        "violation": lambda o: o.allocation.violation,
    }
    EQUAL: ClassVar[dict] = {
        "subset": lambda o: o.estimate.subset.tolist(),
        "consensus": lambda o: o.estimate.consensus,
        "status": lambda o: o.allocation.status,
        "mode": lambda o: o.allocation.mode,
        "backend": lambda o: o.allocation.backend,
        "iterations": lambda o: o.allocation.iterations,
        "detail": lambda o: o.allocation.detail,
        "friction.slipping": lambda o: o.friction.slipping.tolist(),
        "friction.distrusted": lambda o: o.friction.distrusted.tolist(),
    }

    def __init__(self):
        self.worst = dict.fromkeys([*self.ARRAYS, *self.SCALARS], 0.0)
        self.unequal: dict[str, list[int]] = {name: [] for name in self.EQUAL}
        self.type_mismatch: list[str] = []
        self.statuses: dict[str, int] = {}
        self.periods = 0

    def add(self, reference_out, compiled_out) -> None:
        k = self.periods
        self.periods += 1
        for name, get in self.ARRAYS.items():
            diff = float(np.abs(get(compiled_out) - get(reference_out)).max())
            if not diff <= self.worst[name]:  # NaN sticks
                self.worst[name] = diff
        for name, get in self.SCALARS.items():
            diff = abs(get(compiled_out) - get(reference_out))
            if not diff <= self.worst[name]:
                self.worst[name] = diff
        for name, get in self.EQUAL.items():
            if get(compiled_out) != get(reference_out):
                self.unequal[name].append(k)
        if k % 500 == 0 and not self.type_mismatch:
            self.type_mismatch = same_types(compiled_out, reference_out)
        status = reference_out.allocation.status
        self.statuses[status] = self.statuses.get(status, 0) + 1

    def check(self, tolerance: float, variance_tolerance: float = 1e-14) -> None:
        """Assert: equal where it must be, types alike, and within the tolerances (absolute)."""
        assert self.type_mismatch == [], self.type_mismatch
        assert {k: v[:5] for k, v in self.unequal.items() if v} == {}
        loose = {"variance": variance_tolerance, "noise_variance": variance_tolerance}
        over = {
            name: value
            for name, value in self.worst.items()
            if not value <= loose.get(name, tolerance)
        }
        assert over == {}, over
