"""Trajectory segments: analytic derivatives, chaining, config validation."""

import math

import numpy as np
import pytest

from allocator import ConfigError
from allocator.config import Table
from allocator.control.trajectory import (
    Circle,
    Hold,
    Line,
    Sine,
    Trajectory,
    Waypoints,
    trajectory_from_table,
)

SEGMENTS = [
    Sine(50, 0.2, 0.5, 5.0, 0.3, 2.0),
    Circle(10, 0.3, 1.0, 0.5, True, 1.0),
    Circle(10, 0.3, 1.0, 0.5, False, 0.0),
    Line(5, 0.2, 1.0, 1.0),
    Waypoints((0.0, 1.0, 3.0), ((0.0, 0.0), (0.2, 0.1), (0.5, 0.6))),
    Hold(2),
]


@pytest.mark.parametrize("segment", SEGMENTS, ids=lambda s: type(s).__name__)
def test_velocity_and_acceleration_are_derivatives(segment):
    eps = 1e-6
    for tau in np.linspace(0.01, segment.duration - 0.01, 23):
        now, ahead, behind = (np.array(segment.evaluate(t)) for t in (tau, tau + eps, tau - eps))
        np.testing.assert_allclose((ahead[:2] - behind[:2]) / (2 * eps), now[2:4], atol=1e-6)
        np.testing.assert_allclose((ahead[2:4] - behind[2:4]) / (2 * eps), now[4:6], atol=1e-5)
        assert segment.evaluate(0.0)[:2] == pytest.approx((0.0, 0.0), abs=1e-12)


def test_circle_radius_and_speed():
    circle = Circle(20.0, 0.3, 1.5, 0.0, True, 0.0)
    for tau in np.linspace(0, 20, 9):
        x, y, vx, vy, ax, ay = circle.evaluate(tau)
        assert math.hypot(x, y - 1.5) == pytest.approx(1.5)  # left turn: centre at +y
        assert math.hypot(vx, vy) == pytest.approx(0.3)
        assert math.hypot(ax, ay) == pytest.approx(0.3**2 / 1.5)


def test_segments_chain_continuously_and_hold_at_the_end():
    trajectory = Trajectory(SEGMENTS, (1.0, 2.0, 0.3))
    for boundary in trajectory.starts[1:-1]:
        before, after = trajectory.reference(boundary - 1e-9), trajectory.reference(boundary + 1e-9)
        np.testing.assert_allclose(before.pose, after.pose, atol=1e-6)
    end = trajectory.reference(trajectory.duration + 5.0)
    np.testing.assert_allclose(end.velocity, 0.0)
    np.testing.assert_allclose(
        end.pose[:2], trajectory.reference(trajectory.duration - 1e-9).pose[:2], atol=1e-6
    )
    assert all(trajectory.reference(t).pose[2] == 0.3 for t in (0.0, 40.0, 79.0))


def table(segments, start=None):
    data = {"segments": segments}
    if start is not None:
        data["start_pose"] = start
    return Table(data, "exp.toml", "trajectory.")


def test_config_builds_segments():
    built = trajectory_from_table(
        table(
            [
                {"kind": "line", "duration": 2.0, "speed": 0.3, "direction_deg": 90.0},
                {"kind": "hold", "duration": 1.0},
            ],
            [1.0, 0.0, 90.0],
        )
    )
    assert built.duration == 3.0
    np.testing.assert_allclose(built.reference(2.5).pose, [1.0, 0.6, math.pi / 2], atol=1e-12)


@pytest.mark.parametrize(
    "segment, key",
    [
        ({"kind": "line", "duration": 2.0, "speed": 5.0}, "trajectory.segments[0].speed"),
        ({"kind": "spiral", "duration": 2.0}, "trajectory.segments[0].kind"),
        (
            {"kind": "sine", "duration": 2.0, "speed": 0.2, "amplitude": 0.1},
            "trajectory.segments[0].wavelength",
        ),
        ({"kind": "line", "duration": -1.0, "speed": 0.2}, "trajectory.segments[0].duration"),
        ({"kind": "line", "duration": 1.0, "speed": 0.2, "sped": 1}, "trajectory.segments[0].sped"),
        ({"kind": "waypoints", "points": [[0, 0, 0], [1, 10, 0]]}, "trajectory.segments[0].points"),
        (
            {"kind": "circle", "duration": 1e308, "speed": 0.2, "radius": 1.0},
            "trajectory.segments[0].duration",
        ),
        (
            {"kind": "circle", "duration": 1.0, "speed": 0.2, "radius": 1e-300},
            "trajectory.segments[0].radius",
        ),
    ],
)
def test_bad_segments_name_the_key(segment, key):
    with pytest.raises(ConfigError) as info:
        trajectory_from_table(table([segment]))
    assert info.value.key == key


def _paper_like(**options):
    from allocator.control.trajectory import Sine, Trajectory

    return Trajectory(
        [Sine(50.0, 0.2, 0.5, 5.0, ramp=2.0), Sine(50.0, 0.15, 0.3, 3.0)],
        (0.0, 0.0, 0.0),
        **options,
    )


def test_velocity_steps_at_the_joins_are_reported_and_blended():
    """Issue 15: the paper's two sines join with a velocity step (0.2, 0.12) ->
    (0.15, 0.094) m/s; ``blend`` removes it within the limits, position continuous."""
    stepped, blended = _paper_like(), _paper_like(blend=2.0)
    (step,) = stepped.velocity_steps()
    k1, k2 = 2 * math.pi / 5.0, 2 * math.pi / 3.0
    end_vy = 0.5 * k1 * math.cos(k1 * 0.2 * 49.0) * 0.2  # 49 m: 1 m in the ramp, then 48
    assert end_vy == pytest.approx(0.1217, abs=1e-4)
    assert step == pytest.approx(math.hypot(0.15 - 0.2, 0.3 * k2 * 0.15 - end_vy))
    before, after = stepped.reference(50.0 - 1e-9), stepped.reference(50.0)
    assert np.linalg.norm(after.velocity - before.velocity) == pytest.approx(step, rel=1e-6)
    before, after = blended.reference(50.0 - 1e-9), blended.reference(50.0)
    np.testing.assert_allclose(after.velocity, before.velocity, atol=1e-6)
    np.testing.assert_allclose(after.pose, before.pose, atol=1e-9)
    # after the blend: the second sine's own velocity, shifted by the blend's offset
    late_stepped, late_blended = stepped.reference(60.0), blended.reference(60.0)
    np.testing.assert_allclose(late_blended.velocity, late_stepped.velocity, atol=1e-12)
    dv = np.array(stepped.steps[1])
    np.testing.assert_allclose(late_blended.pose[:2], late_stepped.pose[:2] - dv, atol=1e-12)
    # the blended velocity is the integral of the acceleration, the pose of the velocity
    ts = np.linspace(50.0, 53.0, 3001)  # in the blend (the acceleration may step at 50 s)
    refs = [blended.reference(float(t)) for t in ts]
    v = np.array([r.velocity[:2] for r in refs])
    a = np.array([r.acceleration[:2] for r in refs])
    p = np.array([r.pose[:2] for r in refs])
    dt = ts[1] - ts[0]
    np.testing.assert_allclose(np.diff(p, axis=0) / dt, (v[1:] + v[:-1]) / 2, atol=1e-5)
    np.testing.assert_allclose(np.diff(v, axis=0) / dt, (a[1:] + a[:-1]) / 2, atol=1e-4)
    assert stepped.reference(30.0).pose == pytest.approx(blended.reference(30.0).pose)


def test_a_stop_ramp_brings_the_reference_to_rest():
    plain, stopping = _paper_like(), _paper_like(stop_ramp=2.0)
    assert stopping.duration == plain.duration + 2.0
    end = plain.reference(100.0 - 1e-9)
    assert np.linalg.norm(end.velocity) > 0.1 and not plain.reference(100.0).velocity.any()
    np.testing.assert_allclose(stopping.reference(100.0).velocity, end.velocity, atol=1e-6)
    rest = stopping.reference(102.0)
    assert not rest.velocity.any() and not rest.acceleration.any()
    np.testing.assert_allclose(
        rest.pose[:2], plain.reference(100.0).pose[:2] + end.velocity[:2], atol=1e-6
    )  # travels v S / 2 = v over S = 2 s
    np.testing.assert_allclose(stopping.reference(500.0).pose, rest.pose)


def test_blend_and_stop_ramp_beyond_the_limits_are_refused_naming_the_key(tmp_path):
    from allocator.config import read_toml
    from allocator.control.trajectory import trajectory_from_table
    from allocator.errors import ConfigError, InputError

    with pytest.raises(InputError, match="blend: 60 s is longer than segments\\[1\\]"):
        _paper_like(blend=60.0)
    with pytest.raises(InputError, match="stop_ramp: implies a peak deceleration"):
        _paper_like(stop_ramp=0.01)
    with pytest.raises(InputError, match="blend: implies a peak acceleration"):
        _paper_like(blend=0.01)
    path = tmp_path / "t.toml"
    path.write_text(
        "[trajectory]\nstop_ramp = 0.001\n[[trajectory.segments]]\n"
        'kind = "line"\nduration = 5.0\nspeed = 1.0\nramp = 1.0\n'
    )
    with pytest.raises(ConfigError, match="trajectory.stop_ramp: implies a peak deceleration"):
        trajectory_from_table(read_toml(path).table("trajectory"))


def _long_waypoints(points: int) -> Waypoints:
    t = np.arange(points) * 0.5
    xy = np.stack([0.1 * t, 0.2 * np.sin(0.2 * t)], axis=1)
    return Waypoints(tuple(t.tolist()), tuple(map(tuple, xy.tolist())))


def test_regression_waypoints_were_rebuilt_on_every_evaluation(monkeypatch):
    """Issue 14: every ``evaluate`` rebuilt the arrays and slopes from the tuples (a
    10 000-point trajectory raised a period from 0.52 to 3.18 ms; bench/waypoints.py).
    They are built once with the segment: evaluating builds nothing, the cached arrays
    stay the same objects, and the values are those of the old per-call rebuild."""
    from bench.waypoints import evaluate_rebuilding

    segment = _long_waypoints(2000)
    curve, lists = segment._curve, segment._lists
    calls = []
    monkeypatch.setattr(Waypoints, "_slopes", lambda *a: calls.append(a) or np.zeros(0))
    monkeypatch.setattr(np, "asarray", lambda *a, **k: calls.append(a))  # nor any conversion
    taus = np.random.default_rng(4).uniform(0.0, segment.duration, 500).tolist()
    values = [segment.evaluate(tau) for tau in [0.0, *taus, segment.duration]]
    assert calls == []
    assert segment._curve is curve and segment._lists is lists
    assert all(a is b for a, b in zip(segment._curve, curve, strict=True))
    monkeypatch.undo()
    expected = [evaluate_rebuilding(segment, tau) for tau in [0.0, *taus, segment.duration]]
    assert values == expected  # bit for bit


def test_waypoints_are_capped_before_anything_is_copied():
    """At most MAX_WAYPOINTS points, checked on the length alone (a sequence that
    claims 10**9 entries is never iterated), from code, a file and the wire."""
    from allocator.control.trajectory import MAX_WAYPOINTS
    from allocator.errors import InputError

    class Huge:
        def __len__(self):
            return 10**9

        def __iter__(self):
            raise AssertionError("iterated")

    with pytest.raises(InputError, match=f"points: must be 2 to {MAX_WAYPOINTS} points"):
        Waypoints(Huge(), Huge())
    Waypoints((0.0, *range(1, MAX_WAYPOINTS)), ((0.0, 0.0),) * MAX_WAYPOINTS)  # the cap itself
    points = [[float(k), 0.0, 0.0] for k in range(MAX_WAYPOINTS + 1)]
    with pytest.raises(ConfigError, match=f"at most {MAX_WAYPOINTS} points. Got: 10001"):
        trajectory_from_table(table([{"kind": "waypoints", "points": points}]))
