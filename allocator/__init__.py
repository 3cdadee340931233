"""pcv-allocator: slip-aware torque allocation for 4-powered-caster vehicles.

Public API (docs/api.md)::

    from allocator import load_vehicle, SlipEstimator, Allocator
"""

from allocator.allocation import Allocation, Allocator, AllocatorConfig, QpWeights, available_backends
from allocator.control.controller import CONTROLLER_MODES, Controller, PeriodOutput
from allocator.control.law import ComputedTorqueLaw, ControlOutput, Gains, Reference
from allocator.model.dynamics import ReducedDynamics
from allocator.errors import (ConfigError, InputError, MessageError, PcvError, UnknownModeError,
                     UnknownSolverError)
from allocator.estimation.estimator import Estimate, EstimatorConfig, SlipEstimator
from allocator.model.kinematics import JOINT_NAMES
from allocator.model.vehicle import Vehicle, load_vehicle

__all__ = [
    "CONTROLLER_MODES",
    "Controller",
    "PeriodOutput",
    "JOINT_NAMES",
    "Allocation",
    "Allocator",
    "AllocatorConfig",
    "ComputedTorqueLaw",
    "ConfigError",
    "ControlOutput",
    "Estimate",
    "EstimatorConfig",
    "Gains",
    "InputError",
    "MessageError",
    "PcvError",
    "QpWeights",
    "Reference",
    "ReducedDynamics",
    "SlipEstimator",
    "UnknownModeError",
    "UnknownSolverError",
    "Vehicle",
    "available_backends",
    "load_vehicle",
]
