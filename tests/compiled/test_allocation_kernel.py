"""The compiled pinv allocation and QP build against the numpy Allocator (the oracle).

The QP test intercepts ``daqp.solve`` (the numpy backend binds it when the Allocator is
built) to record the exact arrays the numpy path hands to daqp, and compares them with
the ones ``_core.QpBuilder`` fills, on 2000 instances per weight setting: 1000 along a
smooth trajectory with slip episodes and 1000 saturated random ones.
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from allocator import Allocator, AllocatorConfig, QpWeights, _core
from allocator.allocation import PAPER_LAW

from .helpers import paper_vehicle

ARRAY_TOL = 1e-12  # relative to each array's largest entry
TORQUE_TOL = 1e-9  # [N m]


@pytest.fixture(scope="module")
def vehicle():
    return paper_vehicle()


def _instances(vehicle, rng, count, saturated):
    """(wrench, steer, slip, normal_load, feedforward) per instance."""
    steer = rng.uniform(-np.pi, np.pi, 4)
    slip = np.zeros(8)
    static = vehicle.normal_load_static
    for k in range(count):
        if saturated:
            steer = rng.uniform(-np.pi, np.pi, 4)
            wrench = rng.uniform(-1, 1, 3) * np.array([4000.0, 4000.0, 600.0])
            slip = rng.normal(0, 2.0, 8) * (rng.random(8) < 0.4)
        else:
            steer = steer + rng.normal(0, 0.01, 4)
            t = 1e-3 * k
            wrench = np.array([300 * np.sin(3 * t), 250 * np.cos(2 * t), 60 * np.sin(5 * t + 1)])
            wrench = wrench + rng.normal(0, 5.0, 3)
            if rng.random() < 0.02:  # a slip episode starts or ends
                slip = np.zeros(8)
                if rng.random() < 0.7:
                    slip[rng.integers(8)] = rng.uniform(-3, 3)
            slip = slip + rng.normal(0, 0.01, 8)
        load = static * rng.uniform(0.7, 1.3, 4)
        feedforward = rng.normal(0, 0.3, 8)
        yield wrench, steer, slip, load, feedforward


WEIGHTS = {
    "default": QpWeights(),
    "hard-equality": QpWeights(tracking=None),
    "4-faces-no-memory": QpWeights(friction_faces=4, slip_memory=0.0, smoothing=0.0),
    "16-faces-no-limits": QpWeights(friction_faces=16, torque_limits=False, slip=5.0, mu_slip=3.0),
    "no-cones": QpWeights(friction_faces=0, effort=0.5, tracking=10.0),
    "paper-law": PAPER_LAW,
    "null-space-reference": QpWeights(null_space_reference=2.5),
}


def _close(mine, theirs, name):
    scale = max(1.0, float(np.abs(theirs[np.isfinite(theirs)]).max(initial=0.0)))
    assert mine.shape == theirs.shape, (name, mine.shape, theirs.shape)
    finite = np.isfinite(theirs)
    assert np.array_equal(finite, np.isfinite(mine)), name
    np.testing.assert_array_equal(mine[~finite], theirs[~finite], err_msg=name)
    diff = float(np.abs(mine[finite] - theirs[finite]).max(initial=0.0))
    assert diff <= ARRAY_TOL * scale, (name, diff, scale)
    return diff / scale


@pytest.mark.parametrize("name", WEIGHTS)
def test_qp_arrays_match_numpy_build(vehicle, monkeypatch, name):
    recorded = []
    real_solve = daqp.solve

    def recorder(H, f, A, bupper, blower, sense, *args, **kwargs):
        recorded.append(tuple(np.array(a, copy=True) for a in (H, f, A, bupper, blower, sense)))
        return real_solve(H, f, A, bupper, blower, sense, *args, **kwargs)

    monkeypatch.setattr(daqp, "solve", recorder)
    weights = WEIGHTS[name]
    mu = 0.6 if name == "no-cones" else None
    alloc = Allocator(vehicle, "qp", "daqp", AllocatorConfig(weights=weights, mu=mu))
    monkeypatch.setattr(daqp, "solve", real_solve)
    builder = _core.QpBuilder(vehicle, weights, mu)
    n_eq = 0 if weights.tracking is not None else 3
    assert builder.rows == 4 * weights.friction_faces + n_eq
    assert builder.bounds == 8 + builder.rows and builder.equalities == n_eq
    H, f, A = np.empty((8, 8)), np.empty(8), np.empty((builder.rows, 8))
    bupper, blower = np.empty(builder.bounds), np.empty(builder.bounds)
    sense = np.empty(builder.bounds, dtype=np.int32)
    rng = np.random.default_rng(3)
    worst = 0.0
    solved = active = infeasible = 0
    for saturated in (False, True):
        alloc.reset()
        builder.reset()
        for wrench, steer, slip, load, ff in _instances(vehicle, rng, 1000, saturated):
            jac = vehicle.jacobian(steer)
            prev = alloc.torque_prev.copy()
            before = len(recorded)
            result = alloc.allocate(wrench, steer, slip, load, ff)
            assert len(recorded) == before + 1
            builder.build(jac, wrench, slip, load, prev, ff, H, f, A, bupper, blower, sense)
            ref = recorded[-1]
            for mine, theirs, label in zip(
                (H, f, A, bupper, blower), ref[:5], ("H", "f", "A", "bupper", "blower"), strict=True
            ):
                worst = max(worst, _close(mine, theirs, label))
            np.testing.assert_array_equal(sense, ref[5])
            assert sense.dtype == ref[5].dtype
            # daqp on the compiled arrays gives the numpy path's torques
            x, _, exitflag, _ = daqp.solve(H, f, A, bupper, blower, sense)
            if result.status == "optimal":
                assert exitflag == 1
                limits = vehicle.torque_max
                torques = np.minimum(np.maximum(np.asarray(x) + ff, -limits), limits)
                np.testing.assert_allclose(torques, result.torques, rtol=0, atol=TORQUE_TOL)
                solved += 1
                x = np.asarray(x)
                rows = A[: builder.inequalities] @ x
                active += bool(
                    np.any(np.abs(rows - bupper[8 : 8 + builder.inequalities]) < 1e-7)
                    or np.any(np.abs(x - bupper[:8]) < 1e-7)
                    or np.any(np.abs(x - blower[:8]) < 1e-7)
                )
            else:  # the numpy path fell back: daqp fails the same way on the compiled arrays
                assert result.status == "fallback_infeasible" and exitflag == -1, (
                    result.status,
                    exitflag,
                )
                infeasible += 1
        if weights.slip_memory == 0:  # no memory: the last call's wheel slip
            np.testing.assert_array_equal(builder.sigma, np.zeros(4))
    assert solved + infeasible == 2000
    assert solved >= (1000 if weights.tracking is None else 1900), (
        solved
    )  # hard: saturated infeasible
    if weights.friction_faces or weights.torque_limits:
        assert active > 100, active  # constraints were active in many instances


def test_qp_slip_memory(vehicle):
    weights = QpWeights(slip_memory=0.9)
    builder = _core.QpBuilder(vehicle, weights)
    H, f, A = np.empty((8, 8)), np.empty(8), np.empty((builder.rows, 8))
    bupper, blower = np.empty(builder.bounds), np.empty(builder.bounds)
    sense = np.empty(builder.bounds, dtype=np.int32)
    jac, z3, z8 = vehicle.jacobian(np.zeros(4)), np.zeros(3), np.zeros(8)
    slip = np.zeros(8)
    slip[0], slip[1] = 3.0, 4.0
    builder.build(jac, z3, slip, vehicle.normal_load_static, z8, z8, H, f, A, bupper, blower, sense)
    np.testing.assert_allclose(builder.sigma, [5.0, 0, 0, 0])
    builder.build(jac, z3, z8, vehicle.normal_load_static, z8, z8, H, f, A, bupper, blower, sense)
    np.testing.assert_allclose(builder.sigma, [4.5, 0, 0, 0])
    builder.reset()
    np.testing.assert_array_equal(builder.sigma, np.zeros(4))


@pytest.mark.parametrize("gain", [(1.0, 0.1), (0.0, 0.0), (8.0, 2.0)])
def test_pinv_matches_numpy(vehicle, gain):
    alloc = Allocator(vehicle, "pinv", config=AllocatorConfig(null_space_gain=gain))
    compiled = _core.Pinv(vehicle, gain)
    torques = np.empty(8)
    rng = np.random.default_rng(9)
    statuses = {"ok": 0, "saturated": 0}
    worst = 0.0
    for k in range(3000):
        steer = rng.uniform(-np.pi, np.pi, 4)
        scale = [50.0, 400.0, 3000.0][k % 3]
        wrench = rng.uniform(-1, 1, 3) * np.array([scale, scale, scale / 5])
        slip = rng.normal(0, 1.0, 8) * (rng.random(8) < 0.5)
        ff = rng.normal(0, 0.5, 8)
        if k % 500 == 7:  # beyond the caps: scaled wrench, clipped slip
            wrench = wrench * 1e8
            slip = slip * 1e7
        result = alloc.allocate(wrench, steer, slip, feedforward=ff)
        status = compiled.allocate(vehicle.jacobian(steer), wrench, slip, ff, torques)
        assert status == (result.status == "saturated"), (k, result.status, status)
        statuses[result.status] += 1
        worst = max(worst, float(np.abs(torques - result.torques).max()))
    assert worst <= TORQUE_TOL, worst
    assert statuses["ok"] > 300 and statuses["saturated"] > 300, statuses


def test_pinv_null_space_term_changes_internal_forces_only(vehicle):
    compiled, plain = _core.Pinv(vehicle, (5.0, 1.0)), _core.Pinv(vehicle, (0.0, 0.0))
    steer = np.array([0.2, -0.4, 1.0, 2.0])
    jac = vehicle.jacobian(steer)
    wrench, ff = np.array([80.0, -40.0, 10.0]), np.zeros(8)
    slip = np.zeros(8)
    slip[0] = 0.8
    with_term, without = np.empty(8), np.empty(8)
    assert compiled.allocate(jac, wrench, slip, ff, with_term) == 0
    plain.allocate(jac, wrench, slip, ff, without)
    np.testing.assert_allclose(jac.T @ with_term, wrench, atol=1e-9)
    np.testing.assert_allclose(jac.T @ without, wrench, atol=1e-9)
    assert abs(with_term[0]) < abs(without[0])  # the slipping joint's torque is lowered
