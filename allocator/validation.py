"""Argument checks shared by the public API: shape and finiteness, with errors
that name the argument ("steer: must have shape (4,). Got: (3,)")."""

from __future__ import annotations

import numpy as np

from .errors import InputError


def as_vector(name: str, value, size: int) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of length ``size``.

    Raises:
        InputError: wrong shape, non-numeric or non-finite entries.
    """
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(name, f"must be a numeric array of shape ({size},): {exc}") from None
    if array.shape != (size,):
        raise InputError(name, f"must have shape ({size},). Got: {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(name, f"must be finite. Got: {array.tolist()}")
    return array


def as_positive(name: str, value) -> float:
    """Return ``value`` as a finite float > 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"must be a positive number. Got: {value!r}") from None
    if not np.isfinite(number) or number <= 0.0:
        raise InputError(name, f"must be a positive finite number. Got: {value!r}")
    return number


def as_nonnegative(name: str, value) -> float:
    """Return ``value`` as a finite float >= 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"must be a number >= 0. Got: {value!r}") from None
    if not np.isfinite(number) or number < 0.0:
        raise InputError(name, f"must be a finite number >= 0. Got: {value!r}")
    return number
