"""The bindings reject bad arrays with a Python error naming the argument, never a crash,
and write only into the arrays they are given."""

from __future__ import annotations

import numpy as np
import pytest

from allocator import EstimatorConfig, QpWeights, _core

from .helpers import EstimatorBuffers, paper_vehicle


@pytest.fixture(scope="module")
def vehicle():
    return paper_vehicle()


def test_wrong_shapes_raise_value_errors_naming_the_argument(vehicle):
    dyn = _core.Dynamics(vehicle)
    A, B = np.empty((3, 3)), np.empty(3)
    with pytest.raises(ValueError, match=r"^steer: must have shape \(4,\)\. Got: \(3,\)$"):
        dyn.compute(np.zeros(3), np.zeros(3), A, B)
    with pytest.raises(ValueError, match=r"^A: must have shape \(3, 3\)\. Got: \(9,\)$"):
        dyn.compute(np.zeros(4), np.zeros(3), np.empty(9), B)
    with pytest.raises(ValueError, match=r"^twist: must have shape \(3,\)\. Got: \(1, 3\)$"):
        dyn.compute(np.zeros(4), np.zeros((1, 3)), A, B)
    est, out = _core.Estimator(vehicle), EstimatorBuffers()
    with pytest.raises(ValueError, match="^qdot: must have shape"):
        est.estimate(
            np.zeros(8),
            np.zeros(7),
            1e-3,
            True,
            out.twist,
            out.twist_naive,
            out.pose,
            out.slip,
            out.subset,
            out.pred,
            out.jacobian,
            out.info,
        )
    with pytest.raises(ValueError, match="^jacobian: must have shape"):
        est.estimate(
            np.zeros(8),
            np.zeros(8),
            1e-3,
            True,
            out.twist,
            out.twist_naive,
            out.pose,
            out.slip,
            out.subset,
            out.pred,
            np.empty((3, 8)),
            out.info,
        )
    with pytest.raises(ValueError, match="^dt: must be > 0"):
        out.run(est, np.zeros(8), np.zeros(8), 0.0)
    assert est.frames == 0  # a rejected frame leaves no trace in the window
    qp = _core.QpBuilder(vehicle, QpWeights())
    args = [
        np.zeros((8, 3)),
        np.zeros(3),
        np.zeros(8),
        np.ones(4),
        np.zeros(8),
        np.zeros(8),
        np.empty((8, 8)),
        np.empty(8),
        np.empty((qp.rows, 8)),
        np.empty(qp.bounds),
        np.empty(qp.bounds),
        np.empty(qp.bounds, dtype=np.int32),
    ]
    qp.build(*args)
    bad = list(args)
    bad[8] = np.empty((qp.rows + 3, 8))
    with pytest.raises(ValueError, match=rf"^A: must have shape \({qp.rows}, 8\)"):
        qp.build(*bad)
    with pytest.raises(ValueError, match="^torques: must have shape"):
        _core.Pinv(vehicle).allocate(
            np.zeros((8, 3)), np.zeros(3), np.zeros(8), np.zeros(8), np.empty(3)
        )


def test_wrong_dtype_layout_or_readonly_outputs_raise_type_errors(vehicle):
    dyn = _core.Dynamics(vehicle)
    A, B = np.empty((3, 3)), np.empty(3)
    readonly = np.empty(3)
    readonly.flags.writeable = False
    for bad_a, bad_b in (
        (A.astype(np.float32), B),
        (np.empty((3, 3)).T, B),
        (A, readonly),
        (A, [0.0, 0.0, 0.0]),
    ):
        with pytest.raises(TypeError):
            dyn.compute(np.zeros(4), np.zeros(3), bad_a, bad_b)
    qp = _core.QpBuilder(vehicle)
    with pytest.raises(TypeError):  # sense must be int32, as daqp takes it
        qp.build(
            np.zeros((8, 3)),
            np.zeros(3),
            np.zeros(8),
            np.ones(4),
            np.zeros(8),
            np.zeros(8),
            np.empty((8, 8)),
            np.empty(8),
            np.empty((qp.rows, 8)),
            np.empty(qp.bounds),
            np.empty(qp.bounds),
            np.empty(qp.bounds, dtype=np.int64),
        )
    # inputs of another numeric dtype or layout are converted (a copy), outputs are written
    dyn.compute(np.zeros(4, dtype=np.int64), np.zeros((3, 2))[:, 0], A, B)
    np.testing.assert_array_equal(B, np.zeros(3))


def test_bad_settings_raise(vehicle):
    with pytest.raises(ValueError, match="null_space_gain"):
        _core.Pinv(vehicle, (1.0,))
    with pytest.raises(ValueError, match="null_space_gain"):
        _core.Pinv(vehicle, (-1.0, 0.0))
    with pytest.raises(ValueError, match="pose"):
        _core.Estimator(vehicle, EstimatorConfig(), (0.0, 0.0))
    with pytest.raises(AttributeError):  # not a vehicle
        _core.Dynamics(object())


def test_defaults_are_the_packages(vehicle):
    """None settings are the package's defaults (EstimatorConfig(), Gains(), QpWeights())."""
    assert _core.Estimator(vehicle).window == EstimatorConfig().window
    assert _core.QpBuilder(vehicle).rows == 4 * QpWeights().friction_faces
