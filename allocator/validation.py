"""Argument checks shared by the public API: shape and finiteness, with errors
that name the argument ("steer: must have shape (4,). Got: (3,)").

They run on every control period, so the common case (a float64 array of the
right shape) costs a couple of microseconds.
"""

from __future__ import annotations

import math
import re

import numpy as np

from allocator.errors import InputError

#: vehicle ids, experiment and solver names
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,64}")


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


def as_number(name: str, value, *, low: float | None = None, high: float | None = None,
              strict_low: bool = False, wanted: str | None = None) -> float:
    """Return ``value`` as a finite float with ``low <= value <= high`` (``low < value``
    if ``strict_low``).

    Raises:
        InputError: not a real number (bools and strings are not), NaN, infinite or
            out of bounds; ``wanted`` (e.g. "a positive finite number") words the
            message as "must be <wanted>" for all of them.
    """
    if isinstance(value, bool | np.bool_ | str | bytes):
        number = math.nan
    else:
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            number = math.nan
    reason = None
    if not math.isfinite(number):
        reason = "a finite number"
    elif low is not None and (number < low or (strict_low and number == low)):
        reason = f"{'>' if strict_low else '>='} {low}"
    elif high is not None and number > high:
        reason = f"<= {high}"
    if reason is not None:
        raise InputError(name, f"must be {wanted or reason}. Got: {value!r}")
    return number


def as_positive(name: str, value) -> float:
    """Return ``value`` as a finite float > 0."""
    return as_number(name, value, low=0.0, strict_low=True, wanted="a positive finite number")


def as_nonnegative(name: str, value) -> float:
    """Return ``value`` as a finite float >= 0."""
    return as_number(name, value, low=0.0, wanted="a finite number >= 0")


#: [s] accepted range of a control period ``dt`` (time since the previous frame):
#: below 1 ns or above an hour a frame is garbage, and the estimator's noise model
#: (which divides by dt^2) would leave the floats.
MIN_PERIOD, MAX_PERIOD = 1e-9, 3600.0


def as_period(name: str, value) -> float:
    """Return ``value`` as a period [s] in [:data:`MIN_PERIOD`, :data:`MAX_PERIOD`]."""
    number = as_positive(name, value)
    if not MIN_PERIOD <= number <= MAX_PERIOD:
        raise InputError(name, f"must be in [{MIN_PERIOD}, {MAX_PERIOD}] s. Got: {value!r}")
    return number


def as_bounded_vector(name: str, value, size: int, bound: float, unit: str = "") -> np.ndarray:
    """:func:`as_vector` with every ``|entry| <= bound`` (``unit`` for the message)."""
    value = as_vector(name, value, size)
    if not value @ value <= bound * bound and not np.abs(value).max() <= bound:
        raise InputError(name, f"entries must be within +-{bound:g}{unit}. Got: {value.tolist()}")
    return value
