"""The allocation family: pseudo-inverse and QP modes behind one interface."""

from allocator.allocation.allocator import MODES, Allocator, AllocatorConfig
from allocator.allocation.backends import QpSolution, SolveStatus, available_backends, make_backend
from allocator.allocation.problem import (
    PAPER_LAW,
    PARAMETER_SETS,
    AllocationQp,
    QpProblem,
    QpWeights,
)
from allocator.allocation.result import STATUSES, Allocation, AllocationMode, AllocationStatus

__all__ = [
    "MODES",
    "PAPER_LAW",
    "PARAMETER_SETS",
    "STATUSES",
    "Allocation",
    "AllocationMode",
    "AllocationQp",
    "AllocationStatus",
    "Allocator",
    "AllocatorConfig",
    "QpProblem",
    "QpSolution",
    "QpWeights",
    "SolveStatus",
    "available_backends",
    "make_backend",
]
