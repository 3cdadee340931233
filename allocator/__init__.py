"""pcv-allocator: slip-aware torque allocation for 4-powered-caster vehicles."""

from .errors import ConfigError, InputError, PcvError, UnknownModeError, UnknownSolverError
from .vehicle import Vehicle, load_vehicle

__all__ = [
    "ConfigError",
    "InputError",
    "PcvError",
    "UnknownModeError",
    "UnknownSolverError",
    "Vehicle",
    "load_vehicle",
]
