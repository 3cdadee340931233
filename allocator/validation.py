"""Argument checks shared by the public API: shape and finiteness, with errors
that name the argument ("steer: must have shape (4,). Got: (3,)").

They run on every control period, so the common case (a float64 array of the
right shape) costs a couple of microseconds.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError


def as_vector(name: str, value, size: int) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of length ``size``.

    Raises:
        InputError: wrong shape, non-numeric or non-finite entries.
    """
    if type(value) is not np.ndarray or value.dtype != np.float64:
        try:
            value = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(name, f"must be a numeric array of shape ({size},): {exc}") from None
    if value.shape != (size,):
        raise InputError(name, f"must have shape ({size},). Got: {value.shape}")
    # x . x is finite iff every entry is, unless it overflows: then check exactly
    if not math.isfinite(value.dot(value)) and not np.isfinite(value).all():
        raise InputError(name, f"must be finite. Got: {value.tolist()}")
    return value


def _as_bounded(name: str, value, strict: bool) -> float:
    """``value`` as a finite float > 0 (``strict``) or >= 0."""
    wanted = "a positive finite number" if strict else "a finite number >= 0"
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"must be {wanted}. Got: {value!r}") from None
    if not math.isfinite(number) or number < 0.0 or (strict and number == 0.0):
        raise InputError(name, f"must be {wanted}. Got: {value!r}")
    return number


def as_positive(name: str, value) -> float:
    """Return ``value`` as a finite float > 0."""
    return _as_bounded(name, value, strict=True)


def as_nonnegative(name: str, value) -> float:
    """Return ``value`` as a finite float >= 0."""
    return _as_bounded(name, value, strict=False)
