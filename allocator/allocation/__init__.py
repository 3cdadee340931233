"""The allocation family: pseudo-inverse and QP modes behind one interface."""

from .allocator import MODES, Allocator, AllocatorConfig
from .backends import QpSolution, available_backends, make_backend
from .problem import AllocationQp, QpProblem, QpWeights
from .result import STATUSES, Allocation

__all__ = [
    "MODES",
    "STATUSES",
    "Allocation",
    "AllocationQp",
    "Allocator",
    "AllocatorConfig",
    "QpProblem",
    "QpSolution",
    "QpWeights",
    "available_backends",
    "make_backend",
]
