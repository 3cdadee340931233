"""The test bench: a DART multibody plant that emulates the motor drivers.

The allocator never imports this package; it may import the allocator.
:class:`DartPlant` is imported lazily (it needs dartpy, the ``[sim]`` extra); everything
else is numpy.
"""

from allocator.errors import PlantError
from pcv_sim.encoder import Encoder
from pcv_sim.motor_driver import DriverFlags, MotorDriver, MotorDriverConfig
from pcv_sim.plant import EncoderFrame, Plant, PlantConfig, PlantTruth
from pcv_sim.terrain import (
    CirclePatch,
    FrictionEvent,
    FrictionModel,
    MinFriction,
    PatchFriction,
    RandomWheelFriction,
    RectanglePatch,
    ScriptedFriction,
    UniformFriction,
    terrain_from_dict,
)

__all__ = [
    "CirclePatch",
    "DartPlant",
    "DriverFlags",
    "Encoder",
    "EncoderFrame",
    "FrictionEvent",
    "FrictionModel",
    "MinFriction",
    "MotorDriver",
    "MotorDriverConfig",
    "PatchFriction",
    "Plant",
    "PlantConfig",
    "PlantError",
    "PlantTruth",
    "RandomWheelFriction",
    "RectanglePatch",
    "ScriptedFriction",
    "UniformFriction",
    "terrain_from_dict",
]


def __getattr__(name: str) -> type:
    if name == "DartPlant":
        from pcv_sim.dart_plant import DartPlant  # without dartpy: MissingExtraError, [sim]

        return DartPlant
    raise AttributeError(f"module 'pcv_sim' has no attribute {name!r}")
