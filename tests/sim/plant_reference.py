"""The plant's reference outputs, for the bit-identity test of the compiled backend.

    python -m tests.sim.plant_reference --write tests/sim/data/plant_reference.npz

records the torque commands of the first periods of the paper's closed loop (mode qp),
replays them open-loop on every case of :data:`CASES` (each terrain kind, watchdog
gaps, saturating commands, encoder noise with two physics steps per period, no
friction, a vehicle with its own friction model), and stores the commands with a
SHA-256 digest of every output stream of each case (frames, flags, truth, motor
torques). The file in the repository was written by the plant's first (pure Python)
implementation, before the compiled backend existed; tests/sim/test_compiled_plant.py
replays the same commands on both backends and checks every stream against it.
``--check PATH`` recomputes the digests with the installed code and reports each
differing stream (exit 1).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import inspect
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from allocator.model.vehicle import Vehicle, load_vehicle
from pcv_sim.motor_driver import MotorDriverConfig
from pcv_sim.plant import PlantConfig
from pcv_sim.terrain import terrain_from_dict

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs" / "paper.toml"
VEHICLE_PATH = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"
REFERENCE = Path(__file__).parent / "data" / "plant_reference.npz"
PERIODS = 400  # recorded commands (0.4 s at 1 ms)
SEED = 3


class LossyVehicle(Vehicle):
    """A vehicle whose drive-train friction is not the cached model's (the drivers then
    call ``friction_torque`` itself)."""

    def friction_torque(self, joint_rate: np.ndarray) -> np.ndarray:
        return super().friction_torque(joint_rate) + 0.01 * np.sin(joint_rate)


def lossy(vehicle: Vehicle) -> LossyVehicle:
    fields = dataclasses.fields(Vehicle)
    return LossyVehicle(**{f.name: getattr(vehicle, f.name) for f in fields if f.init})


def _patches_near_the_wheels() -> dict[str, Any]:
    # the wheels' contact points start at (+-0.1527, +-0.1527) - (0.02, 0) and the
    # recorded commands move them by about 3 mm along x: patch edges in their way
    return {
        "model": "patches",
        "base_mu": 0.8,
        "patches": [
            {"shape": "circle", "center": [0.1335, 0.1527], "radius": 0.0015, "mu": 0.1},
            {
                "shape": "rectangle",
                "x_min": 0.1335,
                "x_max": 1.0,
                "y_min": -1.0,
                "y_max": 0.0,
                "mu": 0.3,
            },
            {
                "shape": "rectangle",
                "x_min": -1.0,
                "x_max": -0.171,
                "y_min": -1.0,
                "y_max": -0.1,
                "mu": 0.5,
            },
        ],
    }


#: name -> plant, driver and terrain tables, command transform, vehicle variant
CASES: dict[str, dict[str, Any]] = {
    "paper": {"experiment": True},
    "uniform": {"terrain": {"model": "uniform", "mu": 0.8}},
    "patches": {"terrain": _patches_near_the_wheels()},
    "random_wheel": {
        "terrain": {
            "model": "random_wheel",
            "wheel": 2,
            "mu_low": 0.01,
            "mu_high": 0.6,
            "correlation_time": 0.05,
            "seed": 4,
        }
    },
    "scripted": {
        "terrain": {
            "model": "scripted",
            "initial_mu": 0.8,
            "events": [
                {"time": 0.1, "wheel": 3, "mu": 0.05},
                {"time": 0.15, "wheel": 1, "mu": 0.2},
                {"time": 0.2, "wheel": 3, "mu": 0.9},
            ],
        }
    },
    "min_watchdog": {
        "terrain": {
            "model": "min",
            "models": [
                _patches_near_the_wheels(),
                {
                    "model": "random_wheel",
                    "wheel": 1,
                    "mu_low": 0.0,
                    "mu_high": 0.02,
                    "correlation_time": 0.1,
                },
            ],
        },
        "gaps": [(100, 180), (250, 255)],  # no command: hold, then the watchdog trips
    },
    "saturating": {  # commands x 100 on slow motors: saturation, back-EMF
        "scale": (200, 300, 100.0),
        "driver": {"roll_no_load_speed": 3.0, "steer_no_load_speed": 2.0},
    },
    "noise_substeps_no_friction": {
        "plant": {"physics_dt": 0.0005, "control_period": 0.001},
        "driver": {"encoder_noise_std": 1e-4, "friction": False, "current_time_constant": 0.0},
        "terrain": {"model": "uniform", "mu": 0.6},
    },
    "custom_friction": {"lossy": True, "terrain": {"model": "uniform", "mu": 0.8}},
}


def record_commands(periods: int = PERIODS) -> np.ndarray:
    """(periods, 8) torque commands of the paper's closed loop, mode qp [N m]."""
    from allocator.control.controller import Controller
    from pcv_sim.experiment import load_experiment

    experiment = load_experiment(PAPER)
    plant = experiment.build_plant()
    frame = plant.reset(experiment.seed)
    period = plant.config.control_period
    controller = Controller.from_settings(
        experiment.vehicle, "qp", experiment.settings, pose=experiment.trajectory.start_pose
    )
    reference = experiment.trajectory.reference(0.0)
    torques = np.empty((periods, 8))
    for k in range(periods):
        out = controller.step(frame.positions, frame.rates, period, reference)
        torques[k] = out.torques
        frame = plant.step(out.torques)
        reference = experiment.trajectory.reference((k + 1) * period)
    plant.close()
    return torques


def build_plant(case: Mapping[str, Any], backend: str | None = None) -> Any:
    """The case's plant (``backend`` None: the installed code's default, which is the
    only choice of a plant that has no ``backend`` argument)."""
    from pcv_sim.dart_plant import DartPlant
    from pcv_sim.experiment import load_experiment

    kwargs = {} if backend is None else {"backend": backend}
    if case.get("experiment"):
        experiment = load_experiment(PAPER)
        terrain = terrain_from_dict(experiment.terrain) if experiment.terrain else None
        return DartPlant(
            experiment.vehicle, experiment.plant_config, experiment.motor_driver, terrain, **kwargs
        )
    vehicle = load_vehicle(VEHICLE_PATH)
    if case.get("lossy"):
        vehicle = lossy(vehicle)
    return DartPlant(
        vehicle,
        PlantConfig.from_dict(case.get("plant", {})),
        MotorDriverConfig.from_dict(case.get("driver", {})),
        terrain_from_dict(case["terrain"]) if "terrain" in case else None,
        **kwargs,
    )


def case_commands(case: Mapping[str, Any], commands: np.ndarray) -> list[np.ndarray | None]:
    """The commands the case sends (None: no command this period)."""
    sent: list[np.ndarray | None] = [row.copy() for row in commands]
    if "scale" in case:
        begin, end, factor = case["scale"]
        for k in range(begin, end):
            sent[k] = commands[k] * factor
    for begin, end in case.get("gaps", []):
        sent[begin:end] = [None] * (end - begin)
    return sent


def outputs(
    case: Mapping[str, Any], commands: np.ndarray, backend: str | None = None
) -> dict[str, np.ndarray]:
    """Every output stream of the case's plant on the commands: per period (and for
    the frame of reset), the frame, its flags, the truth and the motor torques."""
    streams: dict[str, list[Any]] = {}

    def keep(frame: Any, truth: Any, motor_torque: np.ndarray) -> None:
        values = {
            "frame.seq_stamp": [frame.seq, frame.stamp],
            "frame.positions": frame.positions,
            "frame.rates": frame.rates,
            "frame.flags": np.concatenate(
                [
                    frame.flags.saturated,
                    frame.flags.back_emf_limited,
                    frame.flags.watchdog_tripped,
                ]
            ),
            "truth.stamp": [truth.stamp],
            "truth.pose": truth.pose,
            "truth.twist": truth.twist,
            "truth.contact_slip": truth.contact_slip,
            "truth.mu": truth.mu,
            "truth.contact_points": truth.contact_points,
            "truth.joint_positions": truth.joint_positions,
            "truth.joint_rates": truth.joint_rates,
            "driver.motor_torque": motor_torque,
        }
        for key, value in values.items():
            streams.setdefault(key, []).append(np.asarray(value, dtype=float))

    plant = build_plant(case, backend)
    try:
        frame = plant.reset(SEED)
        keep(frame, plant.truth(), plant.driver.motor_torque)
        for command in case_commands(case, commands):
            frame = plant.step(command)
            keep(frame, plant.truth(), plant.driver.motor_torque)
    finally:
        plant.close()
    return {key: np.array(values) for key, values in streams.items()}


def digests(streams: Mapping[str, np.ndarray]) -> dict[str, str]:
    """SHA-256 of each stream's float64 bytes (every bit of every value)."""
    return {
        key: hashlib.sha256(np.ascontiguousarray(value, dtype=np.float64).tobytes()).hexdigest()
        for key, value in streams.items()
    }


def read_reference(path: Path = REFERENCE) -> tuple[np.ndarray, dict[str, dict[str, str]]]:
    """The stored commands and the digests {case: {stream: sha256}}."""
    with np.load(path) as data:
        return data["commands"], json.loads(str(data["digests"]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, metavar="PATH")
    group.add_argument("--check", type=Path, metavar="PATH")
    args = parser.parse_args(argv)
    if args.write:
        commands = record_commands()
        table = {name: digests(outputs(case, commands)) for name, case in CASES.items()}
        args.write.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(args.write, commands=commands, digests=json.dumps(table, indent=1))
        from pcv_sim import dart_plant

        has_backend = "backend" in inspect.signature(dart_plant.DartPlant).parameters
        print(
            f"wrote {args.write}: {len(table)} cases (plant with a backend argument: {has_backend})"
        )
        return 0
    commands, table = read_reference(args.check)
    bad = 0
    for name, case in CASES.items():
        for key, digest in digests(outputs(case, commands)).items():
            if table[name].get(key) != digest:
                bad += 1
                print(f"{name}: {key} differs")
    print("identical" if bad == 0 else f"{bad} streams differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
