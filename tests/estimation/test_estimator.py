"""Encoder-only twist and slip estimation (eq. 14-18, 23) on seeded synthetic frames."""

import numpy as np
import pytest

from allocator import EstimatorConfig, InputError, SlipEstimator

DT = 1e-3  # [s]


def synthetic_frame(vehicle, rng, noise, n_slipping):
    """A frame of joint rates from a random twist plus noise; n_slipping joints get an
    extra rate of 0.5-5 rad/s (a wheel spinning up or a caster swinging)."""
    steer = rng.uniform(-np.pi, np.pi, 4)
    twist = rng.uniform([-0.5, -0.5, -1.0], [0.5, 0.5, 1.0])
    qdot = vehicle.jacobian(steer) @ twist + rng.normal(size=8) * noise
    slipping = rng.choice(8, n_slipping, replace=False)
    qdot[slipping] += rng.choice([-1.0, 1.0], n_slipping) * rng.uniform(0.5, 5.0, n_slipping)
    q = np.zeros(8)
    q[1::2] = steer
    return q, qdot, twist, slipping


def with_steer(steer):
    q = np.zeros(8)
    q[1::2] = steer
    return q


@pytest.fixture
def estimator(vehicle):
    """The paper's per-frame estimator: the synthetic frames here are independent."""
    return SlipEstimator(vehicle, EstimatorConfig(window=1, hold_time=0.0))  # no hysteresis


def test_subset_excludes_slipping_joints(vehicle, estimator, rng):
    """>= 1000 noisy cases with 0-2 slipping joints: the chosen subset excludes every
    slipping joint in >= 99%, and the twist error is at the noise level (Mahalanobis
    distance under the least-squares covariance of the chosen subset)."""
    noise = estimator.rate_noise(DT)
    excluded, within_noise, cases = 0, 0, 1500
    for k in range(cases):
        q, qdot, twist, slipping = synthetic_frame(vehicle, rng, noise, k % 3)
        estimate = estimator.estimate(q, qdot, DT)
        assert estimate.subset.sum() >= 4
        if not estimate.subset[slipping].any():
            excluded += 1
        rows = vehicle.jacobian(q[1::2])[estimate.subset] / noise[estimate.subset, None]
        error = estimate.twist - twist
        if error @ (rows.T @ rows) @ error < 16.0:  # chi^2(3) beyond 16: p = 0.001
            within_noise += 1
    assert excluded / cases >= 0.99
    assert within_noise / cases >= 0.99


def test_no_slip_equals_naive_estimate(vehicle, estimator, rng):
    noise = estimator.rate_noise(DT)
    all_joints = 0
    for _ in range(1000):
        q, qdot, twist, _ = synthetic_frame(vehicle, rng, noise, 0)
        estimate = estimator.estimate(q, qdot, DT)
        assert estimate.consensus
        if estimate.subset.all():
            all_joints += 1
            np.testing.assert_allclose(estimate.twist, estimate.twist_naive, rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimate.twist, twist, atol=0.02)
    assert all_joints >= 990


def test_exact_rates_give_exact_twist_and_zero_slip(vehicle, estimator, rng):
    for _ in range(100):
        q, qdot, twist, _ = synthetic_frame(vehicle, rng, 0.0, 0)
        estimate = estimator.estimate(q, qdot, DT)
        np.testing.assert_allclose(estimate.twist, twist, atol=1e-10)
        np.testing.assert_allclose(estimate.slip, 0.0, atol=1e-8)
        assert estimate.subset.all()


def test_slip_ratio_sign_and_guard(vehicle, estimator):
    """A roll joint spinning 50 % faster than the motion explains has slip +0.5, in
    either driving direction sign of the excess; a steering joint with ~0 predicted
    rate gets a bounded ratio."""
    steer = np.zeros(4)
    for direction in (1.0, -1.0):
        twist = np.array([0.3 * direction, 0.0, 0.0])
        qdot = vehicle.jacobian(steer) @ twist
        qdot[0] *= 1.5  # roll_1 spins up in the direction of motion
        estimate = estimator.estimate(with_steer(steer), qdot, DT)
        assert not estimate.subset[0]
        assert estimate.slip[0] == pytest.approx(0.5 * direction, rel=1e-9)
        np.testing.assert_allclose(np.delete(estimate.slip, 0), 0.0, atol=1e-9)
    qdot = vehicle.jacobian(steer) @ np.array([0.3, 0.0, 0.0])
    qdot[1] += 1.0  # steer_1 swings while its predicted rate is 0
    estimate = estimator.estimate(with_steer(steer), qdot, DT)
    assert not estimate.subset[1]
    assert estimate.slip[1] == pytest.approx(1.0 / estimator.config.steer_slip_floor)
    qdot[1] += 1e6
    assert estimator.estimate(with_steer(steer), qdot, DT).slip[1] == estimator.config.slip_max


def test_pose_integrates_twist(vehicle, estimator):
    """A constant yaw rate and forward speed trace a circle of radius v / w."""
    steps = 12000
    twist = np.array([0.2, 0.0, 2 * np.pi / (steps * DT)])
    q = np.zeros(8)
    q[1::2] = 0.3
    qdot = vehicle.jacobian(q[1::2]) @ twist
    estimator.reset((1.0, 2.0, 0.0))
    for _ in range(steps):
        estimate = estimator.update(q, qdot, DT)
    np.testing.assert_allclose(estimate.pose[:2], [1.0, 2.0], atol=1e-6)
    assert estimate.pose[2] == pytest.approx(2 * np.pi, abs=1e-9)


def test_triples_near_singular_are_skipped(vehicle, estimator):
    """With every caster at phi_i = beta_i + pi/2 the rolling rows are tangential; the
    estimator still returns a finite twist and uses at least 4 joints."""
    steer = np.array(vehicle.caster_angles) + np.pi / 2
    qdot = vehicle.jacobian(steer) @ np.array([0.0, 0.0, 0.5])
    estimate = estimator.estimate(with_steer(steer), qdot, DT)
    assert np.all(np.isfinite(estimate.twist))
    np.testing.assert_allclose(estimate.twist, [0.0, 0.0, 0.5], atol=1e-9)


def test_bad_input_names_the_argument(estimator):
    with pytest.raises(InputError, match=r"qdot: must have shape \(8,\)"):
        estimator.update(np.zeros(8), np.zeros(7), DT)
    with pytest.raises(InputError, match="q: must be finite"):
        estimator.update(np.full(8, np.nan), np.zeros(8), DT)
    with pytest.raises(InputError, match="dt: must be a positive"):
        estimator.update(np.zeros(8), np.zeros(8), -1e-3)
    with pytest.raises(InputError, match="consensus_factor"):
        EstimatorConfig(consensus_factor=0.0)
    with pytest.raises(InputError, match="window"):
        EstimatorConfig(window=0)


def encoder_sequence(vehicle, twist, steer, extra_rate, frames, counts_per_rev):
    """Quantized positions and count-difference rates of a vehicle moving at a
    constant twist with fixed steering, one joint turning ``extra_rate`` faster."""
    resolution = 2 * np.pi / counts_per_rev
    true_rate = vehicle.jacobian(steer) @ twist + extra_rate
    start = with_steer(steer)
    counts = np.round((start + np.outer(np.arange(frames + 1) * DT, true_rate)) / resolution)
    positions = counts * resolution
    return positions[1:], np.diff(positions, axis=0) / DT


def test_window_detects_a_slip_below_one_count_per_frame(vehicle):
    """roll_1 slips by 0.02 rad/s (1.1 mm/s at the contact; half a count per
    frame): invisible frame by frame, found over a 10-frame window. Pure translation
    with the casters aligned, so the steering angles stay constant. The per-frame
    estimator runs without hysteresis: with it, an occasional detection holds the
    joint out for good (its angle discrepancy keeps growing), which is the point of
    the hold but not of this test."""
    twist = np.array([0.2, 0.05, 0.0])
    steer = np.full(4, np.arctan2(twist[1], twist[0]))
    extra = np.zeros(8)
    extra[0] = 0.02
    positions, rates = encoder_sequence(vehicle, twist, steer, extra, 200, vehicle.counts_per_rev)
    per_frame = SlipEstimator(vehicle, EstimatorConfig(window=1, hold_time=0.0))
    windowed = SlipEstimator(vehicle, EstimatorConfig(window=10))
    kept = {"per_frame": 0, "windowed": 0}
    for k, (q, qdot) in enumerate(zip(positions, rates, strict=False)):
        frame, window = per_frame.update(q, qdot, DT), windowed.update(q, qdot, DT)
        if k >= 20:
            kept["per_frame"] += frame.subset[0]
            kept["windowed"] += window.subset[0]
            assert window.slip[0] > 0  # the sign of the excess rate
    assert kept["per_frame"] > 150  # frame by frame the slip hides in the noise
    assert kept["windowed"] < 10  # over the window it is excluded
    # and the windowed estimator's pose drifts less (truth: constant twist)
    truth = twist[:2] * 200 * DT
    assert np.linalg.norm(windowed.pose[:2] - truth) < np.linalg.norm(per_frame.pose[:2] - truth)


@pytest.mark.parametrize("joint, spike", [(0, 50.0), (4, -30.0), (3, 20.0), (7, 5.0)])
def test_a_one_frame_rate_spike_is_not_integrated_into_the_pose(vehicle, rng, joint, spike):
    """An encoder glitch: one joint's rate off by ``spike`` [rad/s] in one frame of a
    steady-twist, noisy, slip-free drive. The windowed estimator leaves that joint out of
    that frame's twist, so its pose ends where the glitch-free run's does; the naive
    least squares (the classic odometry) integrates the glitch as motion."""
    config = EstimatorConfig()  # windowed: the default
    steer = rng.uniform(-np.pi, np.pi, 4)
    twist = np.array([0.3, -0.1, 0.2])
    noise = SlipEstimator(vehicle, config).rate_noise(DT)
    frames, q = [], with_steer(steer)
    for _ in range(200):  # the joints move as the twist makes them (casters swivel)
        rates = vehicle.jacobian(q[1::2]) @ twist
        q = q + rates * DT
        frames.append((q.copy(), rates + rng.normal(size=8) * noise * 0.3))

    def run(glitch: bool):
        estimator, naive = SlipEstimator(vehicle, config), np.zeros(3)
        for k, (q, qdot) in enumerate(frames):
            qdot = qdot.copy()
            if glitch and k == 150:
                qdot[joint] += spike
            estimate = estimator.update(q, qdot, DT)
            naive += estimate.twist_naive * DT  # psi ~ constant over 0.2 s
        return estimator.pose, naive

    (pose, naive), (clean, clean_naive) = run(True), run(False)
    moved = np.linalg.norm(naive[:2] - clean_naive[:2])
    assert moved > 1e-5  # m: the glitch is large enough to show in the naive odometry
    assert np.linalg.norm(pose[:2] - clean[:2]) < 0.05 * moved


def test_a_wheel_that_slipped_stays_out_until_it_has_agreed_for_hold_time(vehicle):
    """Hysteresis (docs/estimator.md, eq. N4): roll_1 slips by 0.5 rad/s (2.75 cm/s at
    the contact) for 0.3 s, then rolls true. Without the hold it is back in the subset
    as soon as the window no longer holds the slip; with ``hold_time`` = 0.5 s it stays
    out until 0.5 s after that, then comes back."""
    twist = np.array([0.2, 0.05, 0.0])
    steer = np.full(4, np.arctan2(twist[1], twist[0]))
    resolution = 2 * np.pi / vehicle.counts_per_rev
    rates = np.tile(vehicle.jacobian(steer) @ twist, (1500, 1))
    rates[100:400, 0] += 0.5
    angles = with_steer(steer) + np.cumsum(rates * DT, axis=0)
    positions = np.round(angles / resolution) * resolution
    measured = np.diff(np.vstack([with_steer(steer), positions]), axis=0) / DT

    def kept(hold_time):
        estimator = SlipEstimator(vehicle, EstimatorConfig(hold_time=hold_time))
        return np.array(
            [
                estimator.update(q, qdot, DT).subset[0]
                for q, qdot in zip(positions, measured, strict=True)
            ]
        )

    free, held = kept(0.0), kept(0.5)
    assert not free[120:400].any() and not held[120:400].any()  # out while it slips
    assert free[420:].all()  # back once the window is past the slip
    assert not held[420:850].any()  # held for hold_time after that
    assert held[1000:].all()  # and released


def test_a_distrusted_wheel_is_out_while_the_other_wheels_agree(vehicle):
    """``distrust`` (eq. N8) on a steady drive with fine encoders: the distrusted wheel's
    joints leave the subset from the next frame and come back when the distrust ends;
    while roll_3 slips as well, the other six joints do not pass together, so the
    consensus test alone decides (wheel 1 back in, roll_3 out)."""
    twist = np.array([0.2, 0.05, 0.0])
    steer = np.full(4, np.arctan2(twist[1], twist[0]))  # trailing: steady steering
    rates = np.tile(vehicle.jacobian(steer) @ twist, (600, 1))
    rates[400:, 4] += 2.0  # roll_3 spins up
    angles = with_steer(steer) + np.cumsum(rates * DT, axis=0)
    estimator = SlipEstimator(vehicle, EstimatorConfig())
    wheel_1 = np.array([True, False, False, False])
    subsets = []
    for k, (q, qdot) in enumerate(zip(angles, rates, strict=True)):
        if k in (100, 300):
            estimator.distrust(wheel_1 if k == 100 else np.zeros(4, dtype=bool))
        if k == 350:
            estimator.distrust(wheel_1)
        subsets.append(estimator.update(q, qdot, DT).subset)
    subsets = np.array(subsets)
    assert subsets[50:100].all()  # no slip: all 8 joints
    assert not subsets[100:300, :2].any() and subsets[100:300, 2:].all()
    assert subsets[300:350].all()  # trusted again
    assert not subsets[350:400, :2].any()
    assert subsets[420:, :2].all() and not subsets[420:, 4].any()


def _reslipping_wheel(vehicle, episodes, frames):
    """Quantized frames of a steady drive in which roll_1 slips by 0.5 rad/s (2.75 cm/s
    at the contact) during each of ``episodes`` (frame ranges)."""
    twist = np.array([0.2, 0.05, 0.0])
    steer = np.full(4, np.arctan2(twist[1], twist[0]))
    resolution = 2 * np.pi / vehicle.counts_per_rev
    rates = np.tile(vehicle.jacobian(steer) @ twist, (frames, 1))
    for start, end in episodes:
        rates[start:end, 0] += 0.5
    angles = with_steer(steer) + np.cumsum(rates * DT, axis=0)
    positions = np.round(angles / resolution) * resolution
    measured = np.diff(np.vstack([with_steer(steer), positions]), axis=0) / DT
    return positions, measured


def _kept_and_factors(vehicle, config, positions, measured):
    """Per frame: whether roll_1 is in the subset, and wheel 1's hold factor."""
    estimator = SlipEstimator(vehicle, config)
    kept, factor = [], []
    for q, qdot in zip(positions, measured, strict=True):
        kept.append(estimator.update(q, qdot, DT).subset[0])
        factor.append(estimator.hold_factors[0])
    return np.array(kept), np.array(factor)


def test_a_wheel_held_again_soon_is_held_longer(vehicle):
    """The hold's growth (docs/estimator.md, eq. N6), hold_time 0.5 s: roll_1 slips at
    0.1-0.4 s (held until ~0.91 s), again at 1.1-1.2 s, 0.19 s after its release, and
    at 3.9-4.0 s, after a long clean stretch. Without growth each hold lasts 0.5 s;
    with ``hold_growth = 2`` the second lasts 1 s (factor 2) and, the factor having
    decayed over the 1.7 s clean stretch, the third 0.5 s again; ``hold_cap = 1.5``
    limits the second to 0.75 s."""
    positions, measured = _reslipping_wheel(vehicle, [(100, 400), (1100, 1200), (3900, 4000)], 4700)

    def run(**growth):
        return _kept_and_factors(
            vehicle, EstimatorConfig(hold_time=0.5, **growth), positions, measured
        )

    plain, plain_factor = run()
    assert not plain[420:850].any() and plain[1000:1100].all()  # the first hold: 0.5 s
    assert not plain[1120:1650].any() and plain[1800:3900].all()  # the second: 0.5 s
    assert (plain_factor == 1.0).all()

    grown, factor = run(hold_growth=2.0)
    assert not grown[420:850].any() and grown[1000:1100].all()  # the first: as before
    assert factor[1050] == 1.0 and factor[1150] == 2.0  # held again 0.19 s after release
    assert not grown[1120:2150].any() and grown[2300:3900].all()  # the second: 1 s
    assert factor[3000] == 2.0 and factor[3500] == 1.0  # 1 s clean: back to 1
    assert factor[3950] == 1.0  # 1.7 s after the release: not soon, no growth
    assert not grown[3920:4450].any() and grown[4600:].all()  # the third: 0.5 s again

    capped, capped_factor = run(hold_growth=2.0, hold_cap=1.5)
    assert capped_factor.max() == 1.5
    assert not capped[1120:1900].any() and capped[2050:3900].all()  # the second: 0.75 s


def test_the_hold_growth_stops_at_the_cap(vehicle):
    """``hold_time`` 0.1 s, ``hold_growth = 2``, ``hold_cap = 4``: roll_1 slips for 50 ms
    each time 40 ms after its release. The factor climbs 1, 2, 4 and stays at 4 (an
    8 x hold would last until 1.96 s): the fourth hold lasts 0.4 s and the wheel is
    back before the fifth slip; after the last release the factor decays to 1."""
    episodes = [(100, 150), (300, 350), (600, 650), (1100, 1150), (1600, 1650)]
    positions, measured = _reslipping_wheel(vehicle, episodes, 3000)
    config = EstimatorConfig(hold_time=0.1, hold_growth=2.0, hold_cap=4.0)
    kept, factor = _kept_and_factors(vehicle, config, positions, measured)
    assert factor.max() == 4.0
    assert factor[320] == 2.0 and factor[620] == 4.0 and factor[1120] == 4.0
    assert not kept[660:1040].any() and kept[1080:1100].all()  # the third hold: 0.4 s
    assert not kept[1160:1540].any() and kept[1580:1600].all()  # the fourth: 0.4 s too
    assert kept[2100:].all() and factor[-1] == 1.0


def test_no_growth_without_a_hold(vehicle):
    """``hold_growth`` changes nothing where there is no hold (``hold_time = 0``)."""
    positions, measured = _reslipping_wheel(vehicle, [(100, 400), (600, 700)], 1200)
    free, factor = _kept_and_factors(
        vehicle, EstimatorConfig(hold_time=0.0, hold_growth=4.0), positions, measured
    )
    plain, _ = _kept_and_factors(vehicle, EstimatorConfig(hold_time=0.0), positions, measured)
    np.testing.assert_array_equal(free, plain)
    assert (factor == 1.0).all()


def test_the_friction_feedforward_rates_are_the_window_s_on_coarse_encoders(vehicle):
    """``smooth_rates`` (docs/estimator.md, eq. N7): unset, the feedforward rates are the
    window's position differences where the window was lengthened (1024 counts/rev: a
    steering joint turning at 0.05 rad/s reads 0 in most frames and a count, 6.1 rad/s,
    in some; over the window it reads about 0.05), the frame's on the vehicle's fine
    encoders and with a window of frames; set, as set."""
    import dataclasses

    coarse = dataclasses.replace(vehicle, counts_per_rev=1024)
    resolution = 2 * np.pi / coarse.counts_per_rev
    steer = np.full(4, 0.3) + 0.05 * DT * np.arange(1, 1001)[:, None]  # 0.05 rad/s
    angles = np.zeros((1000, 8))
    angles[:, 1::2] = steer
    positions = np.round(angles / resolution) * resolution
    measured = np.diff(np.vstack([with_steer(np.full(4, 0.3)), positions]), axis=0) / DT

    def rates(vehicle, config):
        estimator = SlipEstimator(vehicle, config)
        out = []
        for q, qdot in zip(positions, measured, strict=True):
            estimator.update(q, qdot, DT)
            out.append(estimator.feedforward_rates)
        return estimator.smooth_rates, np.array(out)

    smooth, window = rates(coarse, EstimatorConfig())
    assert smooth
    # the window's: within a count per window (0.045 rad/s) of the true rate, and the
    # friction they give within 10 % of the true one on average
    assert np.abs(window[400:, 1::2] - 0.05).max() < 0.046
    true = coarse.friction_torque(np.full(8, 0.05))[1]
    by_window = np.mean([coarse.friction_torque(r)[1::2] for r in window[400:]])
    assert abs(by_window - true) < 0.1 * true
    # the frame's: mostly 0 and a count (6.1 rad/s) now and then: a quarter of it
    assert (measured[400:, 1::2] == 0.0).mean() > 0.9 and measured[400:, 1::2].max() > 6.0
    by_frame = np.mean([coarse.friction_torque(r)[1::2] for r in measured[400:]])
    assert by_frame < 0.25 * true
    frame_smooth, frame = rates(coarse, EstimatorConfig(smooth_rates=False))
    assert not frame_smooth
    np.testing.assert_array_equal(frame, measured)
    assert not rates(vehicle, EstimatorConfig())[0]  # fine encoders: the frame's
    assert not rates(coarse, EstimatorConfig(window=50))[0]
    assert rates(vehicle, EstimatorConfig(smooth_rates=True))[0]
    with pytest.raises(InputError, match="smooth_rates"):
        EstimatorConfig(smooth_rates=1)


def test_subset_order_ranks_a_whole_wheel_with_one_of_its_joints(vehicle):
    """``subset_order`` (docs/estimator.md, eq. N9) on a steady drive where roll_1 and
    steer_1 both read a small excess (wheel 1 creeping): the two orders may choose
    differently, but with "wheels" no subset leaving out a joint of another wheel is
    chosen while leaving out wheel 1 passes; a bad value names the key."""
    twist = np.array([0.2, 0.05, 0.0])
    steer = np.full(4, np.arctan2(twist[1], twist[0]))
    rates = np.tile(vehicle.jacobian(steer) @ twist, (300, 1))
    rates[100:, 0] += 0.3  # [rad/s] roll_1
    rates[100:, 1] += 0.05  # [rad/s] steer_1
    angles = with_steer(steer) + np.cumsum(rates * DT, axis=0)
    estimator = SlipEstimator(vehicle, EstimatorConfig(subset_order="wheels"))
    subsets = np.array(
        [estimator.update(q, qdot, DT).subset for q, qdot in zip(angles, rates, strict=True)]
    )
    assert subsets[50:100].all()
    assert subsets[150:, 2:].all()  # the other wheels' joints stay in
    assert not subsets[150:, :2].all(axis=1).any()  # wheel 1 not whole in
    with pytest.raises(InputError, match="subset_order"):
        EstimatorConfig(subset_order="most")
