"""Errors raised by the plant side.

Argument and configuration errors reuse the project's tree
(:class:`~allocator.errors.InputError`, :class:`~allocator.errors.ConfigError`);
this module adds the one failure that belongs to a running simulation.
"""

from __future__ import annotations

from allocator.errors import PcvError


class PlantError(PcvError, RuntimeError):
    """The plant cannot do what was asked: not reset yet, already closed, or the
    simulated state became non-finite."""
