"""Synthetic encoder frames like a closed loop's, from a seeded RNG.

A smooth body twist (sines plus random steps, stops included), steering angles
integrated along the no-slip steering rates, wheel angles along the rolling rates;
slip episodes add an excess rate to one or two joints at a time (rolling and
steering); positions are quantized to encoder counts and rates are count differences
over the period (as the motor drivers report them); a few one-frame rate spikes
(encoder glitches) and an irregular period now and then (jitter, a missed frame).
"""

from __future__ import annotations

import numpy as np

N_JOINTS = 8
TWO_PI = 2.0 * np.pi


def synthetic_frames(vehicle, count: int, seed: int = 0, period: float = 0.001):
    """(q, qdot, dt) per frame: arrays (count, 8), (count, 8) and (count,)."""
    rng = np.random.default_rng(seed)
    counts = vehicle.counts_per_rev
    tick = TWO_PI / counts
    angle = np.zeros(N_JOINTS)
    angle[1::2] = rng.uniform(-np.pi, np.pi, 4)
    readings = np.round(angle / tick)
    q_out = np.empty((count, N_JOINTS))
    rate_out = np.empty((count, N_JOINTS))
    dt_out = np.empty(count)
    # twist: sum of sines with random phases, plus piecewise-constant offsets
    freqs = rng.uniform(0.05, 0.6, (3, 3))
    phases = rng.uniform(0, TWO_PI, (3, 3))
    amps = np.array([[0.25, 0.1, 0.05], [0.25, 0.1, 0.05], [0.3, 0.15, 0.05]])
    offset = np.zeros(3)
    slip = np.zeros(N_JOINTS)  # excess rate ratio per joint
    slip_left = 0
    spike_joint, t = -1, 0.0
    for k in range(count):
        u = rng.random()
        dt = period if u > 0.02 else (period * rng.uniform(0.8, 1.2) if u > 0.005 else 2 * period)
        t += dt
        if rng.random() < 0.002:  # a new offset, sometimes a stop
            offset = rng.normal(0, [0.15, 0.15, 0.2]) if rng.random() > 0.2 else np.zeros(3)
        stop = np.sin(0.07 * t) > 0.95  # now and then the vehicle stands still
        nu = (
            0.0 * offset
            if stop
            else offset + (amps * np.sin(TWO_PI * freqs * t + phases)).sum(axis=1)
        )
        if slip_left <= 0 and rng.random() < 0.004:  # a slip episode on 1 or 2 joints
            slip[:] = 0.0
            joints = rng.choice(N_JOINTS, size=rng.integers(1, 3), replace=False)
            slip[joints] = rng.uniform(-0.8, 1.5, len(joints))
            slip_left = int(rng.integers(50, 1500))
        elif slip_left > 0:
            slip_left -= 1
            if slip_left == 0:
                slip[:] = 0.0
        jac = vehicle.jacobian(angle[1::2])
        rate = jac @ nu
        rate = rate * (1.0 + slip) + np.where(slip != 0.0, 0.3 * slip, 0.0)  # slip at rest too
        angle = angle + rate * dt
        new = np.round(angle / tick)
        q = new * tick
        qdot = (new - readings) * tick / dt
        readings = new
        if spike_joint < 0 and rng.random() < 0.001:  # an encoder glitch: one frame
            spike_joint = int(rng.integers(N_JOINTS))
            qdot = qdot.copy()
            qdot[spike_joint] += rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 5.0)
        else:
            spike_joint = -1
        q_out[k] = np.pi - np.mod(np.pi - q, TWO_PI)  # wrapped, as encoders of a turning joint
        rate_out[k] = qdot
        dt_out[k] = dt
    return q_out, rate_out, dt_out
