"""pcv-allocator: slip-aware torque allocation for 4-powered-caster vehicles.

Public API (docs/api.md)::

    from allocator import load_vehicle, SlipEstimator, Allocator
"""

from .allocation import Allocation, Allocator, AllocatorConfig, QpWeights, available_backends
from .controller import CONTROLLER_MODES, Controller, PeriodOutput
from .control import ComputedTorqueLaw, ControlOutput, Gains, Reference
from .dynamics import ReducedDynamics
from .errors import (ConfigError, InputError, MessageError, PcvError, UnknownModeError,
                     UnknownSolverError)
from .estimator import Estimate, EstimatorConfig, SlipEstimator
from .kinematics import JOINT_NAMES
from .vehicle import Vehicle, load_vehicle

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
