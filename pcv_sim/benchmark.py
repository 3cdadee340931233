"""Time the plant: ``python -m pcv_sim.benchmark [--steps N] [--terrain NAME ...]
[--closed-loop S]``.

Prints, per terrain and plant backend (``python``: the reference, ``compiled``: C++;
bit-identical outputs), in one run, the mean wall time per control period [us] of:

- ``bare``: DART's ``world.step`` alone, in a loop with nothing else (warm caches);
- ``step``, ``truth``: ``DartPlant.step`` and ``DartPlant.truth``, each repeated alone;
- ``loop``: ``step`` then ``truth``, as the closed-loop experiment calls them: the
  plant's work per period;
- ``dart``: the part of ``loop`` spent inside ``world.step``;
- ``over``: the plant's overhead above DART, ``loop - dart`` (the target of issue 11
  is <= 40 us); ``loop - bare`` is printed too.

With the paper's vehicle, default drivers and a 1 ms control period, driving with
constant torques. Each figure is the best of 3 runs; each run resets the plant, warms
up for 0.3 s, then times N of each (so that the vehicle stays on the ground box for any
N up to about 15000); the backends alternate within each run.

``--closed-loop S`` adds the same split inside the closed loop of
``configs/paper.toml`` (mode qp, the default controller backend, its terrain) for S
simulated seconds per backend, where the controller runs between the plant's periods.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from allocator.model.vehicle import load_vehicle
from pcv_sim.dart_plant import DartPlant
from pcv_sim.plant import PLANT_BACKENDS
from pcv_sim.terrain import FrictionModel, terrain_from_dict

ROOT = Path(__file__).parents[1]
VEHICLE_FILE = ROOT / "configs/vehicles/paper-4pcv.toml"
PAPER_EXPERIMENT = ROOT / "configs/paper.toml"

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
FIGURES = ("bare", "step", "truth", "loop", "dart")


class _TimedWorld:
    """A DART world whose ``step`` adds its wall time to ``seconds``."""

    def __init__(self, world: Any):
        self.world = world
        self.seconds = 0.0

    def step(self) -> None:
        begin = time.perf_counter()
        self.world.step()
        self.seconds += time.perf_counter() - begin


def _timed(plant: DartPlant) -> _TimedWorld:
    """Route ``plant``'s world steps through a :class:`_TimedWorld` (until its next reset)."""
    timed = _TimedWorld(plant._world)
    plant._world = timed
    return timed


def _run(plant: DartPlant, steps: int) -> dict[str, float]:
    """One run of the open-loop figures [us per period]."""
    torque = np.zeros(8)
    torque[0::2], torque[1::2] = 2.0, 0.05
    plant.reset(seed=0)
    world = plant._world
    assert world is not None
    begin = time.perf_counter()
    for _ in range(steps):
        world.step()
    bare = time.perf_counter() - begin
    plant.reset(seed=0)  # the bare steps left the plant's cached state behind
    for _ in range(300):
        plant.step(torque)
    start = time.perf_counter()
    for _ in range(steps):
        plant.step(torque)
    middle = time.perf_counter()
    for _ in range(steps):
        plant.truth()
    end = time.perf_counter()
    timed = _timed(plant)
    for _ in range(steps):
        plant.step(torque)
        plant.truth()
    loop_end = time.perf_counter()
    seconds = {
        "bare": bare,
        "step": middle - start,
        "truth": end - middle,
        "loop": loop_end - end,
        "dart": timed.seconds,
    }
    return {key: value / steps * 1e6 for key, value in seconds.items()}


def measure(
    terrain: Callable[[], FrictionModel], steps: int, runs: int = 3
) -> dict[str, dict[str, float]]:
    """Per backend, the best of ``runs`` of each figure of :data:`FIGURES` [us]."""
    vehicle = load_vehicle(VEHICLE_FILE)
    plants = {name: DartPlant(vehicle, terrain=terrain(), backend=name) for name in PLANT_BACKENDS}
    best: dict[str, dict[str, float]] = {name: {} for name in PLANT_BACKENDS}
    for _ in range(runs):
        for name, plant in plants.items():
            for key, value in _run(plant, steps).items():
                best[name][key] = min(best[name].get(key, np.inf), value)
    for plant in plants.values():
        plant.close()
    return best


def closed_loop(seconds: float, backend: str) -> dict[str, float]:
    """Mean plant period (``step`` + ``truth``) and its part in ``world.step`` [us] in the
    closed loop of configs/paper.toml, mode qp."""
    from allocator.control.controller import Controller
    from pcv_sim.experiment import load_experiment

    experiment = load_experiment(PAPER_EXPERIMENT).with_duration(seconds)
    plant = experiment.build_plant(backend)
    frame = plant.reset(experiment.seed)
    timed = _timed(plant)
    period = plant.config.control_period
    controller = Controller.from_settings(
        experiment.vehicle, "qp", experiment.settings, pose=experiment.trajectory.start_pose
    )
    steps = round(experiment.duration / period)
    reference = experiment.trajectory.reference(0.0)
    spent = 0.0
    for k in range(steps):
        out = controller.step(frame.positions, frame.rates, period, reference)
        begin = time.perf_counter()
        frame = plant.step(out.torques)
        plant.truth()
        spent += time.perf_counter() - begin
        reference = experiment.trajectory.reference((k + 1) * period)
    plant.close()
    return {"loop": spent / steps * 1e6, "dart": timed.seconds / steps * 1e6}


def _row(label: str, figures: dict[str, float]) -> str:
    cells = "  ".join(f"{key} {figures[key]:6.1f}" for key in FIGURES if key in figures)
    over = figures["loop"] - figures["dart"]
    bare = f"   loop - bare {figures['loop'] - figures['bare']:6.1f}" if "bare" in figures else ""
    return f"{label:28s} {cells}   over {over:6.1f} us{bare}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--terrain", choices=sorted(TERRAINS), nargs="*", default=sorted(TERRAINS))
    parser.add_argument(
        "--closed-loop", type=float, default=0.0, metavar="S", help="simulated seconds"
    )
    args = parser.parse_args(argv)
    print(f"[us per 1 ms period; best of 3 runs of {args.steps} periods; over = loop - dart]")
    for name in args.terrain:
        figures = measure(functools.partial(terrain_from_dict, TERRAINS[name]), args.steps)
        for backend, values in figures.items():
            print(_row(f"terrain {name} {backend}", values))
        ratio = figures["compiled"]["loop"] / figures["python"]["loop"]
        print(f"{'':28s} loop compiled / python {ratio:.2f}")
    if args.closed_loop > 0.0:
        print(f"[closed loop configs/paper.toml, mode qp, {args.closed_loop:g} s]")
        for backend in PLANT_BACKENDS:
            print(_row(f"closed loop {backend}", closed_loop(args.closed_loop, backend)))


if __name__ == "__main__":
    main()
