"""pcv-allocator: slip-aware torque allocation for 4-powered-caster vehicles.

Public API (docs/api.md)::

    from allocator import load_vehicle, SlipEstimator, Allocator, Controller

The names below are loaded on first use, so that ``import allocator.wire`` (or any
other subpackage) does not load pinocchio and the solvers. The package tree shows
the layers (docs/architecture.md): the core (``model``, ``estimation``, ``control``,
``allocation``, ``evaluation``), then ``wire``, ``service``, ``recording``, ``plot``
and ``cli``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "Allocation": "allocator.allocation",
    "AllocationStatus": "allocator.allocation",
    "Allocator": "allocator.allocation",
    "AllocatorConfig": "allocator.allocation",
    "QpWeights": "allocator.allocation",
    "available_backends": "allocator.allocation",
    "CONTROLLER_MODES": "allocator.control.modes",
    "ControllerMode": "allocator.control.modes",
    "Controller": "allocator.control.controller",
    "PeriodOutput": "allocator.control.controller",
    "ComputedTorqueLaw": "allocator.control.law",
    "ControlOutput": "allocator.control.law",
    "Gains": "allocator.control.reference",
    "Reference": "allocator.control.reference",
    "ReducedDynamics": "allocator.model.dynamics",
    "ConfigError": "allocator.errors",
    "InputError": "allocator.errors",
    "MessageError": "allocator.errors",
    "PcvError": "allocator.errors",
    "UnknownModeError": "allocator.errors",
    "UnknownSolverError": "allocator.errors",
    "Estimate": "allocator.estimation.estimator",
    "EstimatorConfig": "allocator.estimation.estimator",
    "SlipEstimator": "allocator.estimation.estimator",
    "JOINT_NAMES": "allocator.model.kinematics",
    "Vehicle": "allocator.model.vehicle",
    "load_vehicle": "allocator.model.vehicle",
}

__all__ = [
    "CONTROLLER_MODES",
    "JOINT_NAMES",
    "Allocation",
    "AllocationStatus",
    "Allocator",
    "AllocatorConfig",
    "ComputedTorqueLaw",
    "ConfigError",
    "ControlOutput",
    "Controller",
    "ControllerMode",
    "Estimate",
    "EstimatorConfig",
    "Gains",
    "InputError",
    "MessageError",
    "PcvError",
    "PeriodOutput",
    "QpWeights",
    "ReducedDynamics",
    "Reference",
    "SlipEstimator",
    "UnknownModeError",
    "UnknownSolverError",
    "Vehicle",
    "available_backends",
    "load_vehicle",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'allocator' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:
    from allocator.allocation import (
        Allocation,
        AllocationStatus,
        Allocator,
        AllocatorConfig,
        QpWeights,
        available_backends,
    )
    from allocator.control.controller import Controller, PeriodOutput
    from allocator.control.law import ComputedTorqueLaw, ControlOutput
    from allocator.control.modes import CONTROLLER_MODES, ControllerMode
    from allocator.control.reference import Gains, Reference
    from allocator.errors import (
        ConfigError,
        InputError,
        MessageError,
        PcvError,
        UnknownModeError,
        UnknownSolverError,
    )
    from allocator.estimation.estimator import Estimate, EstimatorConfig, SlipEstimator
    from allocator.model.dynamics import ReducedDynamics
    from allocator.model.kinematics import JOINT_NAMES
    from allocator.model.vehicle import Vehicle, load_vehicle
