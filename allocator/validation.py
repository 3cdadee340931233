"""The validation of numbers, vectors and config values: one set of rules for the
public API, the plant side (``pcv_sim/``), the config files (:class:`allocator.config.Table`)
and the wire codec (:mod:`allocator.wire.codec`).

A number is a real number (not a bool, a string or bytes; anything ``float()``
takes), finite unless infinity is allowed, within optional bounds. The rules are
:func:`number_problem` and :func:`integer_problem`; each returns the reason that
completes "must be ..." (``"a number"``, ``"finite"``, ``">= 0.0"``, ``"<= 2.0"``,
``"an integer"``, ``"in [1, 4]"``) or None. The ``as_*`` functions raise
:class:`~allocator.errors.InputError` naming the argument ("steer: must have shape
(4,). Got: (3,)", "dt: must be finite. Got: nan"); a config table raises a
:class:`~allocator.errors.ConfigError` with the same reason, the codec a
:class:`~allocator.errors.MessageError`.

They run on every control period, so the common case (a float64 array of the
right shape) costs a couple of microseconds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocator.errors import InputError, shown

#: vehicle ids, experiment and solver names
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,64}")


def as_vector(name: str, value: Any, size: int) -> NDArray[np.float64]:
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


def number_problem(
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    strict_low: bool = False,
    allow_inf: bool = False,
) -> str | None:
    """Why ``value`` is not a number with ``low <= value <= high`` (``low < value`` if
    ``strict_low``), finite unless ``allow_inf``; None if it is.

    Returns:
        the end of "must be ...": ``"a number"`` (not a real number, or NaN when
        infinity is allowed), ``"finite"``, ``"> low"``, ``">= low"``, ``"<= high"``.
    """
    if isinstance(value, bool | np.bool_ | str | bytes):
        return "a number"
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        return "a number"
    if not math.isfinite(number):
        if math.isnan(number):
            return "a number" if allow_inf else "finite"
        if not allow_inf:
            return "finite"
    if low is not None and (number < low or (strict_low and number == low)):
        return f"{'>' if strict_low else '>='} {low}"
    if high is not None and number > high:
        return f"<= {high}"
    return None


def integer_problem(value: Any, *, low: int | None = None, high: int | None = None) -> str | None:
    """Why ``value`` is not an int (bools are not) in ``[low, high]``; None if it is.

    Returns:
        the end of "must be ...": ``"an integer"``, ``">= low"``, ``"<= high"`` or
        ``"in [low, high]"`` (both bounds set).
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        return "an integer"
    if (low is not None and value < low) or (high is not None and value > high):
        if low is not None and high is not None:
            return f"in [{low}, {high}]"
        return f">= {low}" if low is not None else f"<= {high}"
    return None


def as_number(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    strict_low: bool = False,
    allow_inf: bool = False,
    wanted: str | None = None,
) -> float:
    """Return ``value`` as a float by :func:`number_problem`'s rules.

    Raises:
        InputError: "<name>: must be <reason>. Got: <value>"; ``wanted`` (e.g. "a
            positive finite number") words the reason for every failure.
    """
    reason = number_problem(value, low=low, high=high, strict_low=strict_low, allow_inf=allow_inf)
    if reason is not None:
        raise InputError(name, f"must be {wanted or reason}. Got: {shown(value)}")
    return float(value)


def as_integer(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int by :func:`integer_problem`'s rules.

    Raises:
        InputError: not an integer (bools are rejected) or out of bounds.
    """
    reason = integer_problem(value, low=low, high=high)
    if reason is not None:
        raise InputError(name, f"must be {reason}. Got: {shown(value)}")
    return int(value)


def as_wheel(name: str, value: Any) -> int:
    """Return a caster number 1..4 (as in the joint names ``roll_1 .. roll_4``)."""
    return as_integer(name, value, low=1, high=4)


def as_flag(name: str, value: Any) -> bool:
    """Return ``value`` if it is a bool, else raise :class:`InputError`."""
    if not isinstance(value, bool):
        raise InputError(name, f"must be true or false. Got: {shown(value)}")
    return value


def as_numbers(name: str, value: Any, length: int) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``length`` finite floats (``name[i]`` names an entry)."""
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != length:
        raise InputError(name, f"must be a sequence of {length} numbers. Got: {shown(value)}")
    return tuple(as_number(f"{name}[{i}]", v) for i, v in enumerate(value))


def as_float_list(
    name: str, values: Sequence[float], size: int, low: float | None = None
) -> Sequence[float]:
    """Return ``values``, a list of floats (e.g. a protobuf repeated double), checked:
    ``size`` entries, finite, each ``>= low`` if set.

    On Python floats: for 8 values that is 4x faster than the same checks in numpy.

    Raises:
        InputError: "must have <size> values. Got: <n>", "must be finite. Got: [...]",
            "must be >= <low>. Got: [...]".
    """
    if len(values) != size:
        raise InputError(name, f"must have {size} values. Got: {len(values)}")
    # a finite sum means finite entries; an infinite one may be an overflow: check each
    if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
        raise InputError(name, f"must be finite. Got: {values}")
    if low is not None and min(values) < low:
        raise InputError(name, f"must be >= {low}. Got: {values}")
    return values


def renamed(exc: InputError, argument: str) -> InputError:
    """The same error reported for another argument name (e.g. ``patches[0].mu``)."""
    return InputError(argument, reason_of(exc))


def reason_of(exc: InputError) -> str:
    """The message of an :class:`InputError` without its ``"argument: "`` prefix."""
    return str(exc)[len(exc.argument) + 2 :]


def check_at_most(name: str, value: float, high: float, unit: str = "") -> float:
    """Return ``value`` if it is at most ``high`` (the documented upper end of a gain or
    weight: ``unit`` for the message), else raise :class:`InputError` "<name>: must be
    <= <high>. Got: <value>"."""
    if not value <= high:
        raise InputError(name, f"must be <= {high:g}{unit}. Got: {shown(value)}")
    return value


def as_positive(name: str, value: Any) -> float:
    """Return ``value`` as a finite float > 0."""
    return as_number(name, value, low=0.0, strict_low=True, wanted="a positive finite number")


def as_nonnegative(name: str, value: Any) -> float:
    """Return ``value`` as a finite float >= 0."""
    return as_number(name, value, low=0.0, wanted="a finite number >= 0")


#: [s] accepted range of a control period ``dt`` (time since the previous frame):
#: below 1 ns or above an hour a frame is garbage, and the estimator's noise model
#: (which divides by dt^2) would leave the floats.
MIN_PERIOD, MAX_PERIOD = 1e-9, 3600.0
#: [s] longest simulated run or ``--duration`` (a run keeps every period in memory)
MAX_DURATION = 3600.0


def as_period(name: str, value: Any) -> float:
    """Return ``value`` as a period [s] in [:data:`MIN_PERIOD`, :data:`MAX_PERIOD`]."""
    number = as_positive(name, value)
    if not MIN_PERIOD <= number <= MAX_PERIOD:
        raise InputError(name, f"must be in [{MIN_PERIOD}, {MAX_PERIOD}] s. Got: {shown(value)}")
    return number


def as_bounded_vector(
    name: str, value: Any, size: int, bound: float, unit: str = ""
) -> NDArray[np.float64]:
    """:func:`as_vector` with every ``|entry| <= bound`` (``unit`` for the message)."""
    value = as_vector(name, value, size)
    if not value @ value <= bound * bound and not np.abs(value).max() <= bound:
        raise InputError(name, f"entries must be within +-{bound:g}{unit}. Got: {value.tolist()}")
    return value
