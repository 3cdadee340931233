"""The estimator on coarse encoders (issue 13 item 3): quantized closed-loop-like frames
at 4096 and 1024 counts per joint revolution, with wheel slips of the size the scenario
suite produces (a contact slip of 1-3 cm/s, configs/scenarios/: "slip excited" is
> 1 cm/s; the paper scenario's wheel 1 peaks at 3 cm/s), rolling and lateral."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocator import EstimatorConfig, SlipEstimator

DT = 1e-3  # [s]
TWO_PI = 2.0 * np.pi


def slipping_drive(vehicle, counts_per_rev, frames, seed):
    """Quantized positions and count-difference rates of a drive with a smooth twist
    (sines, 0.1-0.3 m/s and up to 0.3 rad/s), casters steering along the no-slip rates;
    slip episodes of 0.3-1.5 s on one wheel at a time, 1-2.5 s apart, each with a
    contact slip of 1-3 cm/s in a random direction (roll joint: its longitudinal part
    / r, steering joint: its lateral part / b).

    Returns (q, qdot, slip): (frames, 8) arrays, slip the joints' excess rates as
    contact speeds [m/s] (roll: longitudinal, steering: lateral)."""
    rng = np.random.default_rng(seed)
    tick = TWO_PI / counts_per_rev
    radius, offset = vehicle.wheel_radius, vehicle.caster_offset
    freqs = rng.uniform(0.05, 0.3, 3)
    phases = rng.uniform(0.0, TWO_PI, 3)
    angle = np.zeros(8)
    angle[1::2] = rng.uniform(-np.pi, np.pi, 4)
    last = np.round(angle / tick)
    q_out, rate_out = np.empty((frames, 8)), np.empty((frames, 8))
    slip = np.zeros((frames, 8))
    excess = np.zeros(8)
    switch = int(rng.integers(1000, 2500))
    for k in range(frames):
        t = k * DT
        nu = np.array([0.2, 0.1, 0.2]) * np.sin(TWO_PI * freqs * t + phases) + [0.1, 0.0, 0.0]
        if k == switch:
            if excess.any():
                excess[:] = 0.0
                switch += int(rng.integers(1000, 2500))
            else:
                wheel = int(rng.integers(4))
                speed, direction = rng.uniform(0.01, 0.03), rng.uniform(0.0, TWO_PI)
                excess[2 * wheel] = speed * np.cos(direction) / radius
                excess[2 * wheel + 1] = speed * np.sin(direction) / offset
                switch += int(rng.integers(300, 1500))
        angle = angle + (vehicle.jacobian(angle[1::2]) @ nu + excess) * DT
        counts = np.round(angle / tick)
        q_out[k] = np.pi - np.mod(np.pi - counts * tick, TWO_PI)  # wrapped readings
        rate_out[k] = (counts - last) * tick / DT
        last = counts
        slip[k] = excess * np.array([radius, offset] * 4)
    return q_out, rate_out, slip


@pytest.mark.parametrize("counts_per_rev", [4096, 1024])
def test_the_subset_excludes_slipping_joints_on_coarse_encoders(vehicle, counts_per_rev):
    """>= 1000 frames with a slipping wheel (counted from one window span after the
    slip begins, when the window holds it): the chosen subset excludes every slipping
    joint in >= 95 % of them; and 1 s after a slip it is all 8 joints in >= 85 % of
    the frames, at least 6 in >= 99 % (a wheel held a while longer, the hysteresis).
    A joint slips when its part of the contact slip exceeds 3 mm/s, 3x the window's
    rate noise (``window_speed_noise``); a smaller part (a direction almost along the
    other joint) is neither slip nor calm."""
    coarse = dataclasses.replace(vehicle, counts_per_rev=counts_per_rev)
    estimator = SlipEstimator(coarse, EstimatorConfig())
    assert estimator.window_time is not None  # set in time from the resolution
    settle = int(np.ceil(estimator.window_time / DT))
    q, qdot, slip = slipping_drive(coarse, counts_per_rev, 12_000, seed=counts_per_rev)
    slipping = np.abs(slip) > 3e-3
    onset = np.zeros(8, dtype=int)  # frames each joint has been slipping
    since = 0  # frames since the last slip
    excluded = cases = calm = 0
    sizes = np.zeros(9, dtype=int)  # subset sizes in the frames 1 s after a slip
    for k in range(len(q)):
        estimate = estimator.update(q[k], qdot[k], DT)
        onset = np.where(slipping[k], onset + 1, 0)
        since = 0 if slip[k].any() else since + 1
        if k < 200:  # the window fills
            continue
        if slipping[k].any():
            if onset[slipping[k]].min() > settle:
                cases += 1
                excluded += not estimate.subset[slipping[k]].any()
        elif since > 1000:
            calm += 1
            sizes[estimate.subset_size] += 1
    assert cases >= 1000
    assert excluded / cases >= 0.95, (excluded, cases)
    assert calm >= 1000
    assert sizes[8] / calm >= 0.85, sizes
    assert sizes[6:].sum() / calm >= 0.99, sizes
