"""Time the plant: ``python -m sim.benchmark [--steps N] [--terrain NAME]``.

Prints the mean wall time [us] of ``DartPlant.step``, of ``DartPlant.truth`` and of
``step`` followed by ``truth`` ("loop": the closed-loop experiment's per-period
plant work; ``truth`` right after DART's step costs more than ``truth`` repeated),
with the paper's vehicle, default drivers and a 1 ms control period, while driving
with constant torques. Best of 3 runs; each run resets the plant, warms up for
0.3 s, then times N steps, N truths and N loop periods (so that the vehicle stays
on the ground box for any N up to about 15000).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from allocator.model.vehicle import load_vehicle
from sim.dart_plant import DartPlant
from sim.terrain import FrictionModel, terrain_from_dict

VEHICLE_FILE = Path(__file__).parents[1] / "configs/vehicles/paper-4pcv.toml"

TERRAINS: dict[str, dict[str, Any]] = {
    "uniform": {"model": "uniform", "mu": 0.8},
    "paper": {
        "model": "min",
        "models": [
            {"model": "uniform", "mu": 0.8},
            {
                "model": "random_wheel",
                "wheel": 1,
                "mu_low": 0.02,
                "mu_high": 0.3,
                "correlation_time": 1.0,
            },
        ],
    },
    "patches": {
        "model": "patches",
        "base_mu": 0.8,
        "patches": [
            {"shape": "circle", "center": [0.5, 0.0], "radius": 0.3, "mu": 0.1},
            {
                "shape": "rectangle",
                "x_min": 1.0,
                "x_max": 3.0,
                "y_min": -1.0,
                "y_max": 1.0,
                "mu": 0.4,
            },
        ],
    },
}


def measure(terrain: FrictionModel, steps: int) -> tuple[float, float, float]:
    """Mean (step, truth, step + truth) wall times [us], best of 3 runs."""
    plant = DartPlant(load_vehicle(VEHICLE_FILE), terrain=terrain)
    torque = np.zeros(8)
    torque[0::2], torque[1::2] = 2.0, 0.05
    step_times, truth_times, loop_times = [], [], []
    for _ in range(3):
        plant.reset(seed=0)
        for _ in range(300):
            plant.step(torque)
        start = time.perf_counter()
        for _ in range(steps):
            plant.step(torque)
        middle = time.perf_counter()
        for _ in range(steps):
            plant.truth()
        end = time.perf_counter()
        for _ in range(steps):
            plant.step(torque)
            plant.truth()
        loop_end = time.perf_counter()
        step_times.append((middle - start) / steps * 1e6)
        truth_times.append((end - middle) / steps * 1e6)
        loop_times.append((loop_end - end) / steps * 1e6)
    plant.close()
    return min(step_times), min(truth_times), min(loop_times)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--terrain", choices=sorted(TERRAINS), nargs="*", default=sorted(TERRAINS))
    args = parser.parse_args(argv)
    for name in args.terrain:
        step_us, truth_us, loop_us = measure(terrain_from_dict(TERRAINS[name]), args.steps)
        print(
            f"terrain {name:8s} step {step_us:6.1f} us   truth {truth_us:6.1f} us   "
            f"loop {loop_us:6.1f} us"
        )


if __name__ == "__main__":
    main()
