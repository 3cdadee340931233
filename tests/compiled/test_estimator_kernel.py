"""The compiled estimator update against the numpy SlipEstimator (the oracle).

Same subset every frame, twist and slip within 1e-9, on synthetic closed-loop-like
frames (tests/compiled/frames.py: slips, stops, glitches, irregular periods) with the
default settings, the paper's per-frame estimator (window 1) and other settings.
The subset variance ``s4 - |mean|^2 s0`` cancels terms of order |X|^2: it is
compared with an absolute tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator import EstimatorConfig, SlipEstimator, _core

from .frames import synthetic_frames
from .helpers import EstimatorBuffers, EstimatorComparison, paper_vehicle

TOL = 1e-9  # twist, slip, pose, predicted rates
VARIANCE_TOL = 1e-13  # [(m/s)^2] absolute; a held joint may force a larger-variance subset


@pytest.fixture(scope="module")
def vehicle():
    return paper_vehicle()


@pytest.fixture(scope="module")
def frames(vehicle):
    return synthetic_frames(vehicle, 24_000, seed=11)


def _compare(vehicle, config, q, qdot, dt, pose=(0.3, -0.2, 2.5)):
    cmp = EstimatorComparison(
        SlipEstimator(vehicle, config, pose), _core.Estimator(vehicle, config, pose)
    )
    for k in range(len(dt)):
        cmp.step(q[k], qdot[k], float(dt[k]))
    return cmp


def _assert_agree(cmp: EstimatorComparison):
    assert cmp.subset_mismatch == [], f"subset differs at frames {cmp.subset_mismatch[:10]}"
    assert cmp.index_mismatch == []
    assert cmp.consensus_mismatch == [], f"consensus differs at {cmp.consensus_mismatch[:10]}"
    for name in ("twist", "twist_naive", "slip", "pose", "joint_rate_pred"):
        assert cmp.worst[name] <= TOL, (name, cmp.worst[name])
    assert cmp.worst["jacobian"] <= 1e-12, cmp.worst["jacobian"]
    assert cmp.worst["variance"] <= VARIANCE_TOL, cmp.worst["variance"]
    assert cmp.worst["noise_variance"] <= VARIANCE_TOL, cmp.worst["noise_variance"]


def test_default_settings_24000_frames(vehicle, frames):
    q, qdot, dt = frames
    cmp = _compare(vehicle, EstimatorConfig(), q, qdot, dt)
    assert cmp.frames == 24_000
    _assert_agree(cmp)
    # the frames exercise every subset size and the failed-consensus fallback
    assert all(cmp.sizes[m] > 0 for m in range(4, 9)), cmp.sizes
    assert cmp.failed_consensus > 0


def test_per_frame_estimator_window_1(vehicle, frames):
    q, qdot, dt = frames
    cmp = _compare(vehicle, EstimatorConfig(window=1), q[:6000], qdot[:6000], dt[:6000])
    _assert_agree(cmp)
    assert all(cmp.sizes[m] > 0 for m in range(4, 9)), cmp.sizes


@pytest.mark.parametrize(
    "config",
    [
        EstimatorConfig(
            window=3,
            length_scale=0.5,
            min_volume=0.2,
            consensus_factor=2.0,
            roll_slip_floor=0.1,
            steer_slip_floor=1.0,
            slip_max=3.0,
            spike_gate=4.0,
        ),
        EstimatorConfig(
            window=25,
            roll_angle_noise=1e-4,
            steer_angle_noise=3e-4,
            rate_noise_floor=1e-2,
            spike_gate=1e6,
        ),
        EstimatorConfig(subset_order="wheels"),
        EstimatorConfig(subset_order="wheels", hold_time=0.05),
    ],
    ids=["window3-tight", "window25-noisy", "wheel-order", "wheel-order-hold"],
)
def test_other_settings(vehicle, frames, config):
    q, qdot, dt = frames
    cmp = _compare(vehicle, config, q[6000:12000], qdot[6000:12000], dt[6000:12000])
    _assert_agree(cmp)


def test_integrate_false_keeps_the_pose(vehicle, frames):
    q, qdot, dt = frames
    numpy_est, compiled = SlipEstimator(vehicle), _core.Estimator(vehicle)
    out = EstimatorBuffers()
    for k in range(50):
        e = numpy_est.estimate(q[k], qdot[k], float(dt[k]), integrate=False)
        out.run(compiled, q[k], qdot[k], float(dt[k]), integrate=False)
        np.testing.assert_allclose(out.twist, e.twist, rtol=0, atol=TOL)
    np.testing.assert_array_equal(out.pose, np.zeros(3))
    np.testing.assert_array_equal(compiled.pose, np.zeros(3))


def test_state_read_and_reset(vehicle, frames):
    q, qdot, dt = frames
    config = EstimatorConfig(window=4)
    compiled = _core.Estimator(vehicle, config, (1.0, 2.0, 0.5))
    np.testing.assert_array_equal(compiled.pose, [1.0, 2.0, 0.5])
    assert compiled.window == 4 and compiled.frames == 0 and compiled.span == 0.0
    out = EstimatorBuffers()
    first = []
    for k in range(20):
        out.run(compiled, q[k], qdot[k], float(dt[k]))
        first.append(out.twist.copy())
        assert compiled.frames == min(k + 1, config.window + 1)
    assert compiled.span == pytest.approx(float(dt[16:20].sum()), abs=1e-15)
    np.testing.assert_array_equal(compiled.pose, out.pose)
    assert not np.array_equal(compiled.pose, [1.0, 2.0, 0.5])
    # reset: the same frames give the same estimates again (the window was forgotten)
    compiled.reset((1.0, 2.0, 0.5))
    assert compiled.frames == 0 and compiled.span == 0.0
    for k in range(20):
        out.run(compiled, q[k], qdot[k], float(dt[k]))
        np.testing.assert_array_equal(out.twist, first[k])
    compiled.pose = (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(compiled.pose, np.zeros(3))
    # the numpy estimator after reset agrees with the compiled one after reset
    numpy_est = SlipEstimator(vehicle, config)
    compiled.reset()
    cmp = EstimatorComparison(numpy_est, compiled)
    for k in range(200):
        cmp.step(q[k], qdot[k], float(dt[k]))
    _assert_agree(cmp)


def test_subset_table_order():
    """Index i of subset_masks() is the numpy estimator's subset i: M = 8 first, then
    itertools.combinations order within each M."""
    import itertools

    masks = _core.Estimator.subset_masks()
    expected = [s for m in range(8, 3, -1) for s in itertools.combinations(range(8), m)]
    assert masks.shape == (163, 8) and masks.dtype == bool
    assert [tuple(np.flatnonzero(row)) for row in masks] == expected


def test_frames_exercise_the_spike_gate(vehicle, frames):
    """The glitches of the synthetic frames trip the spike gate (so the agreement above
    covers that branch): without the gate the twist differs on those frames."""
    q, qdot, dt = frames
    gated, ungated = (
        _core.Estimator(vehicle),
        _core.Estimator(vehicle, EstimatorConfig(spike_gate=1e6)),
    )
    a, b = EstimatorBuffers(), EstimatorBuffers()
    tripped = 0
    for k in range(len(dt)):
        a.run(gated, q[k], qdot[k], float(dt[k]))
        b.run(ungated, q[k], qdot[k], float(dt[k]))
        np.testing.assert_array_equal(a.subset, b.subset)
        tripped += not np.array_equal(a.twist, b.twist)
    assert tripped >= 10, tripped


@pytest.mark.parametrize("counts_per_rev", [4096, 1024])
def test_window_set_in_time_on_coarse_encoders(vehicle, counts_per_rev):
    """The default window, set in time from the resolution (35 ms at 4096, 138 ms at 1024
    counts/rev; irregular periods change its frame count): both backends agree, and hold
    the same span."""
    import dataclasses

    coarse = dataclasses.replace(vehicle, counts_per_rev=counts_per_rev)
    q, qdot, dt = synthetic_frames(coarse, 6000, seed=counts_per_rev)
    config = EstimatorConfig()
    cmp = _compare(coarse, config, q, qdot, dt)
    _assert_agree(cmp)
    numpy_est, compiled = SlipEstimator(coarse, config), _core.Estimator(coarse, config)
    assert compiled.window is None
    assert compiled.window_time == numpy_est.window_time
    assert numpy_est.window_time == pytest.approx(0.0345 * 4096 / counts_per_rev, rel=0.01)
    out = EstimatorBuffers()
    for k in range(400):
        numpy_est.estimate(q[k], qdot[k], float(dt[k]), integrate=True)
        out.run(compiled, q[k], qdot[k], float(dt[k]))
    assert compiled.frames == len(numpy_est._positions)
    assert compiled.span == pytest.approx(numpy_est._span, abs=1e-12)
    assert compiled.span >= numpy_est.window_time


@pytest.mark.parametrize(
    ("counts_per_rev", "config"),
    [
        (1024, EstimatorConfig(hold_growth=2.0, hold_cap=8.0)),
        (4096, EstimatorConfig(hold_growth=2.0, hold_cap=8.0)),
        (None, EstimatorConfig(hold_time=0.05, hold_growth=3.0, hold_cap=20.0)),
    ],
    ids=["1024", "4096", "fine-hold-50ms"],
)
def test_hold_growth(vehicle, counts_per_rev, config):
    """The hold's growth (docs/estimator.md, eq. N6) in both backends: on synthetic
    frames with slips, stops, glitches and irregular periods, the same subsets, twists
    and slips as above, and every frame the same hold factor per wheel, bit for bit.
    The frames make the holds grow to the cap, and (but at 1024 counts/rev, where some
    joint of every wheel is held again within 4.4 s all along) shrink again."""
    import dataclasses

    coarse = vehicle
    if counts_per_rev is not None:
        coarse = dataclasses.replace(vehicle, counts_per_rev=counts_per_rev)
    q, qdot, dt = synthetic_frames(coarse, 12_000, seed=23)
    cmp = EstimatorComparison(SlipEstimator(coarse, config), _core.Estimator(coarse, config))
    factors = np.empty((len(dt), 4))
    for k in range(len(dt)):
        cmp.step(q[k], qdot[k], float(dt[k]))
        factors[k] = cmp.numpy.hold_factors
        np.testing.assert_array_equal(cmp.compiled.hold_factors, factors[k], err_msg=f"frame {k}")
    _assert_agree(cmp)
    assert factors.max() == config.hold_cap
    change = np.diff(factors, axis=0)
    assert (change > 0).sum() >= 10
    if counts_per_rev != 1024:
        assert (change < 0).sum() >= 4


@pytest.mark.parametrize(
    ("counts_per_rev", "config"),
    [
        (1024, EstimatorConfig()),
        (4096, EstimatorConfig()),
        (None, EstimatorConfig(smooth_rates=True)),
    ],
    ids=["1024", "4096", "fine-smooth"],
)
def test_feedforward_rates(vehicle, counts_per_rev, config):
    """The rates for the friction feedforward (``smooth_rates``, docs/estimator.md eq. N7):
    the window's on coarse encoders (and where set), the same in both backends."""
    import dataclasses

    coarse = vehicle
    if counts_per_rev is not None:
        coarse = dataclasses.replace(vehicle, counts_per_rev=counts_per_rev)
    q, qdot, dt = synthetic_frames(coarse, 3000, seed=29)
    cmp = EstimatorComparison(SlipEstimator(coarse, config), _core.Estimator(coarse, config))
    assert cmp.numpy.smooth_rates and cmp.compiled.smooth_rates
    worst = 0.0
    for k in range(len(dt)):
        cmp.step(q[k], qdot[k], float(dt[k]))
        worst = max(
            worst, float(np.abs(cmp.compiled.feedforward_rates - cmp.numpy.feedforward_rates).max())
        )
        if k > 100:
            assert not np.array_equal(cmp.numpy.feedforward_rates, qdot[k])
    _assert_agree(cmp)
    assert worst <= 1e-12, worst


@pytest.mark.parametrize("config", [EstimatorConfig(), EstimatorConfig(hold_time=0.05)])
def test_a_distrusted_wheel(vehicle, frames, config):
    """``distrust`` (eq. N8) in both backends: every 500 frames another wheel (or none)
    is distrusted; the same subsets and twists, and the distrusted wheel's joints are
    out of the subset far more often than an estimator without the distrust leaves
    them out (not always: most of these frames have a slipping joint elsewhere, and
    then the others do not pass together)."""
    q, qdot, dt = frames
    cmp = EstimatorComparison(SlipEstimator(vehicle, config), _core.Estimator(vehicle, config))
    trusting = SlipEstimator(vehicle, config)
    out_of_subset, out_anyway, frames_distrusted = 0, 0, 0
    for k in range(8000):
        if k % 500 == 0:
            wheels = np.zeros(4, dtype=bool)
            if (k // 500) % 5 < 4:
                wheels[(k // 500) % 5] = True
            cmp.numpy.distrust(wheels)
            cmp.compiled.distrust(wheels)
        cmp.step(q[k], qdot[k], float(dt[k]))
        subset = trusting.estimate(q[k], qdot[k], float(dt[k]), integrate=True).subset
        if wheels.any():
            joints = np.repeat(wheels, 2)
            frames_distrusted += 1
            out_of_subset += not cmp.out.subset[joints].any()
            out_anyway += not subset[joints].any()
    _assert_agree(cmp)
    assert frames_distrusted == 6500  # 13 of the 16 stretches
    assert out_of_subset >= 5 * out_anyway, (out_of_subset, out_anyway)
