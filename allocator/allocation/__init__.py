"""The allocation family: pseudo-inverse and QP modes behind one interface."""

from allocator.allocation.allocator import MODES, Allocator, AllocatorConfig
from allocator.allocation.backends import QpSolution, available_backends, make_backend
from allocator.allocation.problem import AllocationQp, QpProblem, QpWeights
from allocator.allocation.result import STATUSES, Allocation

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
