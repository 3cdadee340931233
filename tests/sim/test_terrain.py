"""Terrain friction models: documented values, determinism, config validation."""

import math

import numpy as np
import pytest

from allocator.errors import ConfigError, InputError
from pcv_sim.terrain import (
    CirclePatch,
    FrictionEvent,
    MaxFriction,
    MinFriction,
    PatchFriction,
    RandomWheelFriction,
    RectanglePatch,
    ScriptedFriction,
    UniformFriction,
    terrain_from_dict,
)

ORIGIN = np.zeros((4, 2))


def test_uniform_gives_mu_to_every_wheel():
    model = UniformFriction(0.7)
    np.testing.assert_array_equal(model.mu(3.0, ORIGIN), np.full(4, 0.7))
    assert not model.uses_position


def test_patches_apply_by_position_and_last_listed_wins():
    model = PatchFriction(
        0.9,
        [
            RectanglePatch.checked(0.0, 2.0, -1.0, 1.0, 0.3),
            CirclePatch.checked((1.0, 0.0), 0.5, 0.05),  # inside the rectangle: overrides it
        ],
    )
    points = np.array(
        [
            [1.0, 0.2],  # circle
            [1.8, 0.9],  # rectangle only
            [2.0, 1.0],  # rectangle corner (bounds inclusive)
            [5.0, 0.0],
        ]
    )  # base
    np.testing.assert_array_equal(model.mu(0.0, points), [0.05, 0.3, 0.3, 0.9])
    assert model.uses_position


def test_random_wheel_hits_its_knots_and_stays_in_bounds():
    model = RandomWheelFriction(wheel=2, mu_low=0.1, mu_high=0.4, correlation_time=0.5, seed=7)
    times = np.linspace(-1.0, 20.0, 4001)
    values = np.array([model.mu(t, ORIGIN) for t in times])
    assert np.all(np.isinf(values[:, [0, 2, 3]]))  # other wheels unconstrained
    wheel = values[:, 1]
    assert wheel.min() >= 0.1 and wheel.max() <= 0.4
    assert wheel.max() - wheel.min() > 0.15  # it does vary over 40 correlation times
    for k in range(5):
        assert model.value(0.5 * k) == pytest.approx(model.knot(k), abs=1e-12)
    assert model.value(-0.3) == model.knot(0)
    # smooth: the largest change over dt is bounded by the smoothstep slope 1.5 (high-low)/T
    dt = times[1] - times[0]
    assert np.max(np.abs(np.diff(wheel))) <= 1.5 * 0.3 / 0.5 * dt + 1e-12


def test_random_wheel_same_seed_same_sequence_any_query_order():
    times = np.linspace(0.0, 30.0, 301)
    a = RandomWheelFriction(1, 0.05, 0.4, 0.3, seed=3)
    b = RandomWheelFriction(1, 0.05, 0.4, 0.3, seed=3)
    forward = [a.value(t) for t in times]
    backward = [b.value(t) for t in times[::-1]][::-1]
    assert forward == backward
    b.reset(11)
    assert [b.value(t) for t in times] != forward  # the run's seed changes the realization
    a.reset(11)
    b.reset(11)
    assert [a.value(t) for t in times] == [b.value(t) for t in times]
    c = RandomWheelFriction(1, 0.05, 0.4, 0.3, seed=4)
    assert [c.value(t) for t in times] != forward


def test_scripted_events_step_at_their_times():
    model = ScriptedFriction(
        [
            FrictionEvent(2.0, 1, 0.1),
            FrictionEvent(1.0, 1, 0.5),
            FrictionEvent(1.0, 3, 0.2),
            FrictionEvent(1.0, 3, 0.25),
        ],
        initial_mu=0.9,
    )
    np.testing.assert_array_equal(model.mu(0.99, ORIGIN), [0.9, 0.9, 0.9, 0.9])
    np.testing.assert_array_equal(model.mu(1.0, ORIGIN), [0.5, 0.9, 0.25, 0.9])
    np.testing.assert_array_equal(model.mu(5.0, ORIGIN), [0.1, 0.9, 0.25, 0.9])


def test_min_composes_models():
    model = MinFriction([UniformFriction(0.8), ScriptedFriction([FrictionEvent(1.0, 4, 0.1)])])
    np.testing.assert_array_equal(model.mu(0.0, ORIGIN), [0.8] * 4)
    np.testing.assert_array_equal(model.mu(1.5, ORIGIN), [0.8, 0.8, 0.8, 0.1])


def test_max_confines_a_random_signal_to_a_window():
    # wheel 2's seeded signal from t = 1 s to 2 s, no opinion (inf) before and after
    window = ScriptedFriction([FrictionEvent(1.0, 2, 0.0), FrictionEvent(2.0, 2, math.inf)])
    signal = RandomWheelFriction(2, 0.03, 0.05, 0.5, seed=3)
    model = MaxFriction([signal, window])
    np.testing.assert_array_equal(model.mu(0.5, ORIGIN), [math.inf] * 4)
    inside = model.mu(1.5, ORIGIN)
    assert inside[1] == signal.value(1.5) and 0.03 <= inside[1] <= 0.05
    np.testing.assert_array_equal(np.delete(inside, 1), [math.inf] * 3)
    np.testing.assert_array_equal(model.mu(2.5, ORIGIN), [math.inf] * 4)
    ground = terrain_from_dict(
        {
            "model": "min",
            "models": [
                {"model": "uniform", "mu": 0.8},
                {
                    "model": "max",
                    "models": [
                        {
                            "model": "random_wheel",
                            "wheel": 2,
                            "mu_low": 0.03,
                            "mu_high": 0.05,
                            "correlation_time": 0.5,
                            "seed": 3,
                        },
                        {
                            "model": "scripted",
                            "events": [
                                {"time": 1.0, "wheel": 2, "mu": 0.0},
                                {"time": 2.0, "wheel": 2, "mu": math.inf},
                            ],
                        },
                    ],
                },
            ],
        }
    )
    np.testing.assert_array_equal(ground.mu(1.5, ORIGIN), [0.8, inside[1], 0.8, 0.8])
    np.testing.assert_array_equal(ground.mu(2.5, ORIGIN), [0.8] * 4)


def test_from_dict_builds_the_paper_terrain():
    table = {
        "model": "min",
        "models": [
            {
                "model": "patches",
                "base_mu": 0.8,
                "patches": [
                    {
                        "shape": "rectangle",
                        "x_min": 1.0,
                        "x_max": 2.0,
                        "y_min": -5.0,
                        "y_max": 5.0,
                        "mu": 0.4,
                    },
                    {"shape": "circle", "center": [4.0, 0.0], "radius": 1.0, "mu": 0.3},
                ],
            },
            {
                "model": "random_wheel",
                "wheel": 1,
                "mu_low": 0.05,
                "mu_high": 0.3,
                "correlation_time": 0.5,
                "seed": 2,
            },
            {"model": "scripted", "events": [{"time": 10.0, "wheel": 3, "mu": 0.2}]},
            {"model": "uniform", "mu": 1.0},
        ],
    }
    model = terrain_from_dict(table)
    assert model.uses_position
    random_wheel = RandomWheelFriction(1, 0.05, 0.3, 0.5, seed=2)
    points = np.array([[0.0, 0.0], [1.5, 0.0], [4.0, 0.5], [9.0, 9.0]])
    expected = [min(0.8, random_wheel.value(12.0)), 0.4, 0.2, 0.8]
    np.testing.assert_allclose(model.mu(12.0, points), expected, rtol=0, atol=0)


@pytest.mark.parametrize(
    "table, key, value",
    [
        ({"model": "uniform", "mu": -0.1}, "terrain.mu", -0.1),
        ({"model": "uniform", "mu": True}, "terrain.mu", True),
        ({"model": "uniform"}, "terrain.mu", None),
        ({"model": "uniform", "mu": 1.0, "mu_typo": 2}, "terrain.mu_typo", None),
        ({"model": "ice"}, "terrain.model", "ice"),
        (
            {
                "model": "random_wheel",
                "wheel": 5,
                "mu_low": 0.1,
                "mu_high": 0.2,
                "correlation_time": 1.0,
            },
            "terrain.wheel",
            5,
        ),
        (
            {
                "model": "random_wheel",
                "wheel": 1,
                "mu_low": 0.3,
                "mu_high": 0.2,
                "correlation_time": 1.0,
            },
            "terrain.mu_high",
            0.2,
        ),
        (
            {
                "model": "random_wheel",
                "wheel": 1,
                "mu_low": 0.1,
                "mu_high": 0.2,
                "correlation_time": 0.0,
            },
            "terrain.correlation_time",
            0.0,
        ),
        (
            {
                "model": "patches",
                "base_mu": 1.0,
                "patches": [
                    {
                        "shape": "rectangle",
                        "x_min": 1.0,
                        "x_max": 0.0,
                        "y_min": 0.0,
                        "y_max": 1.0,
                        "mu": 0.1,
                    }
                ],
            },
            "terrain.patches[0].x_max",
            0.0,
        ),
        (
            {
                "model": "patches",
                "base_mu": 1.0,
                "patches": [{"shape": "circle", "center": [0.0], "radius": 1.0, "mu": 0.1}],
            },
            "terrain.patches[0].center",
            [0.0],
        ),
        (
            {"model": "patches", "base_mu": 1.0, "patches": [{"shape": "hexagon"}]},
            "terrain.patches[0].shape",
            "hexagon",
        ),
        (
            {"model": "scripted", "events": [{"time": 1.0, "wheel": 0, "mu": 0.1}]},
            "terrain.events[0].wheel",
            0,
        ),
        (
            {"model": "min", "models": [{"model": "uniform", "mu": float("nan")}]},
            "terrain.models[0].mu",
            None,
        ),
        ({"model": "min", "models": []}, "terrain.models", []),
    ],
)
def test_from_dict_errors_name_key_and_value(table, key, value):
    with pytest.raises(ConfigError) as info:
        terrain_from_dict(table)
    assert info.value.key == key
    if value is not None:
        assert info.value.value == value
    assert key in str(info.value)


def test_mu_validates_its_arguments():
    model = UniformFriction(0.5)
    with pytest.raises(InputError, match="contact_xy"):
        model.mu(0.0, np.zeros((3, 2)))
    with pytest.raises(InputError, match="time"):
        model.mu(math.nan, ORIGIN)
    with pytest.raises(InputError, match=r"patches\[0\].mu"):
        PatchFriction(1.0, [RectanglePatch(0.0, 1.0, 0.0, 1.0, -2.0)])
