"""Key expressions of the Zenoh service, under the per-vehicle prefix ``pcv/<vehicle>/``
(design.md, "Service (Zenoh)"; docs/service.md)."""

from __future__ import annotations

from typing import NamedTuple

from allocator.errors import InputError, shown
from allocator.validation import NAME_PATTERN


class VehicleKeys(NamedTuple):
    """The keys of one vehicle.

    Attributes:
        encoders: ``EncoderFrame``, plant -> allocator.
        torques: ``TorqueCommand``, allocator -> plant.
        trajectory: ``Trajectory``, client -> allocator.
        state: ``AllocatorState``, allocator -> clients.
        mode: queryable, ``ModeRequest`` -> ``ModeReply``.
        truth: ``GroundTruth``, plant -> evaluator.
        alive_allocator, alive_plant: liveliness tokens of the two nodes.
        health: queryable of the allocator node, its health JSON
            (:mod:`allocator.service.health`).
    """

    encoders: str
    torques: str
    trajectory: str
    state: str
    mode: str
    truth: str
    alive_allocator: str
    alive_plant: str
    health: str


def vehicle_keys(vehicle: str) -> VehicleKeys:
    """The keys under ``pcv/<vehicle>/``.

    Raises:
        InputError: ``vehicle`` does not match ``[A-Za-z0-9_.-]{1,64}``.
    """
    if not isinstance(vehicle, str) or not NAME_PATTERN.fullmatch(vehicle):
        raise InputError("vehicle", f"must match {NAME_PATTERN.pattern}. Got: {shown(vehicle)}")
    prefix = f"pcv/{vehicle}/"
    return VehicleKeys(
        *(
            prefix + name
            for name in (
                "encoders",
                "torques",
                "trajectory",
                "state",
                "mode",
                "truth",
                "alive/allocator",
                "alive/plant",
                "health",
            )
        )
    )
