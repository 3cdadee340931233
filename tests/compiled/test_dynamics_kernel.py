"""The closed-form reduced dynamics and the compiled computed-torque law against the
numpy/pinocchio oracle (ReducedDynamics, ComputedTorqueLaw)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from allocator import ComputedTorqueLaw, Gains, ReducedDynamics, Reference, _core

from .helpers import paper_vehicle

TOL = 1e-10  # A [kg, kg m, kg m^2], B [N, N m]: absolute


def _vehicles():
    paper = paper_vehicle()
    # other geometry and mass distribution: heavy casters, long offset, uneven angles
    other = dataclasses.replace(
        paper,
        caster_offset=0.05,
        wheel_mass=6.0,
        steer_link_mass=4.0,
        wheel_radius=0.1,
        caster_distance=0.25,
        steer_axis_drop=0.12,
        caster_angles=tuple(np.radians([30.0, 150.0, 200.0, 300.0])),
    )
    return {"paper": paper, "heavy-casters": other}


VEHICLES = _vehicles()


def _states(rng, count, speed):
    for _ in range(count):
        steer = rng.uniform(-2 * np.pi, 2 * np.pi, 4)
        twist = rng.uniform(-1.0, 1.0, 3) * np.array([speed, speed, 2 * speed])
        yield steer, twist


@pytest.mark.parametrize("name", VEHICLES)
def test_closed_form_matches_pinocchio(name):
    vehicle = VEHICLES[name]
    oracle, compiled = ReducedDynamics(vehicle), _core.Dynamics(vehicle)
    A, B = np.empty((3, 3)), np.empty(3)
    rng = np.random.default_rng(5)
    worst_a = worst_b = 0.0
    largest_b = 0.0
    for speed in (0.05, 0.5, 2.0):  # B grows with the steering rates (C's 1/b): ~1e3 N at 2 m/s
        for steer, twist in _states(rng, 700, speed):
            A_ref, B_ref = oracle.compute(steer, twist)
            compiled.compute(steer, twist, A, B)
            worst_a = max(worst_a, float(np.abs(A - A_ref).max()))
            worst_b = max(worst_b, float(np.abs(B - B_ref).max()))
            largest_b = max(largest_b, float(np.abs(B_ref).max()))
    assert worst_a <= TOL, worst_a
    assert worst_b <= TOL, worst_b
    assert largest_b > 100.0  # the states reach large velocity-dependent forces


def test_caster_masses_matter():
    """The massless-caster formula of design.md is off by several per cent on this
    vehicle: the closed form is not that formula (a test that can fail)."""
    vehicle = VEHICLES["paper"]
    compiled = _core.Dynamics(vehicle)
    massless = ReducedDynamics(vehicle, massless_casters=True)
    A, B = np.empty((3, 3)), np.empty(3)
    steer, twist = np.array([0.3, -1.0, 2.0, 0.5]), np.array([0.2, -0.1, 0.3])
    compiled.compute(steer, twist, A, B)
    A_massless, _ = massless.compute(steer, twist)
    assert np.abs(A - A_massless).max() > 1e-3 * np.abs(A).max()
    np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(A) > 0)


def _reference(rng):
    return Reference(
        rng.uniform(-5, 5, 3) + np.array([0, 0, 0]), rng.normal(0, 0.3, 3), rng.normal(0, 0.5, 3)
    )


@pytest.mark.parametrize("friction", [True, False])
@pytest.mark.parametrize("name", VEHICLES)
def test_law_matches_numpy(name, friction):
    vehicle = VEHICLES[name]
    gains = Gains(kp=(4.0, 6.0, 3.0), kd=(4.0, 2.5, 5.0))
    law = ComputedTorqueLaw(vehicle, gains, friction_compensation=friction)
    compiled = _core.Law(vehicle, gains, friction)
    wrench, ff, accel, error = np.empty(3), np.empty(8), np.empty(3), np.empty(3)
    rng = np.random.default_rng(7)
    worst = dict(wrench=0.0, feedforward=0.0, accel=0.0, error=0.0)
    for k in range(1500):
        ref = _reference(rng)
        # headings on both sides of +-pi, errors across the wrap
        pose = np.array([*rng.uniform(-5, 5, 2), rng.choice([-1, 1]) * rng.uniform(2.5, 3.6)])
        if k % 3 == 0:
            ref = ref._replace(pose=np.array([ref.pose[0], ref.pose[1], -pose[2]]))
        twist = rng.uniform(-1, 1, 3) * [0.5, 0.5, 1.0]
        steer = rng.uniform(-np.pi, np.pi, 4)
        qdot = rng.normal(0, 5.0, 8) * (rng.random(8) > 0.1)  # some joints at rest
        out = law.compute(ref, pose, twist, steer, qdot)
        compiled.compute(
            ref.pose,
            ref.velocity,
            ref.acceleration,
            pose,
            twist,
            steer,
            qdot,
            wrench,
            ff,
            accel,
            error,
        )
        for key, mine, theirs in (
            ("wrench", wrench, out.wrench),
            ("feedforward", ff, out.feedforward),
            ("accel", accel, out.acceleration_body),
            ("error", error, out.pose_error),
        ):
            worst[key] = max(worst[key], float(np.abs(mine - theirs).max()))
    assert worst["wrench"] <= 1e-9, worst
    assert worst["feedforward"] <= 1e-12 and worst["accel"] <= 1e-12, worst
    assert worst["error"] <= 1e-12, worst
    if not friction:
        np.testing.assert_array_equal(ff, np.zeros(8))


def test_law_heading_error_is_wrapped():
    vehicle = VEHICLES["paper"]
    compiled = _core.Law(vehicle)  # default gains, friction compensation on
    wrench, ff, accel, error = np.empty(3), np.empty(8), np.empty(3), np.empty(3)
    z3 = np.zeros(3)
    compiled.compute(
        np.array([0, 0, math.pi - 0.1]),
        z3,
        z3,
        np.array([0, 0, -math.pi + 0.1]),
        z3,
        np.zeros(4),
        np.zeros(8),
        wrench,
        ff,
        accel,
        error,
    )
    assert error[2] == pytest.approx(-0.2, abs=1e-12)
