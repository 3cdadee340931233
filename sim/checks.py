"""Argument checks for the plant side, and the bridge from them to config errors.

Every constructor in ``sim/`` validates its own arguments and raises
:class:`~allocator.errors.InputError` naming the argument. Config tables use the
same names as the arguments, so :func:`build_from_table` turns such an error into
a :class:`~allocator.errors.ConfigError` naming the dotted key and the value.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from allocator.config import Table
from allocator.errors import ConfigError, InputError

T = TypeVar("T")


def as_number(name: str, value: Any, *, low: float | None = None, high: float | None = None,
              strict_low: bool = False, allow_inf: bool = False) -> float:
    """Return ``value`` as a float with ``low <= value <= high`` (``low < value`` if strict).

    Raises:
        InputError: not a real number, NaN, infinite (unless ``allow_inf``) or out of bounds.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(name, f"must be a number. Got: {value!r}")
    number = float(value)
    if math.isnan(number) or (math.isinf(number) and not allow_inf):
        raise InputError(name, f"must be {'a number' if allow_inf else 'finite'}. Got: {value!r}")
    if low is not None and (number < low or (strict_low and number == low)):
        raise InputError(name, f"must be {'>' if strict_low else '>='} {low}. Got: {value!r}")
    if high is not None and number > high:
        raise InputError(name, f"must be <= {high}. Got: {value!r}")
    return number


def as_integer(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int in ``[low, high]``.

    Raises:
        InputError: not an integer (bools are rejected) or out of bounds.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(name, f"must be an integer. Got: {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise InputError(name, f"must be in [{low}, {high}]. Got: {value!r}")
    return value


def as_wheel(name: str, value: Any) -> int:
    """Return a caster number 1..4 (as in the joint names ``roll_1 .. roll_4``)."""
    return as_integer(name, value, low=1, high=4)


def as_flag(name: str, value: Any) -> bool:
    """Return ``value`` if it is a bool, else raise :class:`InputError`."""
    if not isinstance(value, bool):
        raise InputError(name, f"must be true or false. Got: {value!r}")
    return value


def as_numbers(name: str, value: Any, length: int) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``length`` finite floats."""
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != length:
        raise InputError(name, f"must be a sequence of {length} numbers. Got: {value!r}")
    return tuple(as_number(f"{name}[{i}]", v) for i, v in enumerate(value))


def _message(exc: InputError) -> str:
    """The message of an :class:`InputError` without its ``"argument: "`` prefix."""
    return str(exc)[len(exc.argument) + 2:]


def renamed(exc: InputError, argument: str) -> InputError:
    """The same error reported for another argument name (e.g. ``patches[0].mu``)."""
    return InputError(argument, _message(exc))


def as_table(data: Mapping | Table, prefix: str) -> Table:
    """Wrap a plain mapping (e.g. a parsed TOML table) as a :class:`Table`.

    Args:
        data: the mapping, or a :class:`Table` already (returned unchanged, so
            errors keep naming the file it came from).
        prefix: dotted prefix of its keys in error messages, e.g. ``"terrain."``.
    """
    if isinstance(data, Table):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError("<dict>", prefix.rstrip(".") or "<root>", "must be a table", data)
    return Table(dict(data), "<dict>", prefix)


def build_from_table(table: Table, factory: Callable[..., T], *, ignore: tuple[str, ...] = (),
                     **converted: Any) -> T:
    """Call ``factory`` with the table's keys as keyword arguments.

    The known and required keys are the factory's parameters; keys in ``ignore``
    are allowed and not passed; ``converted`` replaces the raw values of some
    keys (e.g. a list of sub-tables already built into objects). An
    :class:`InputError` whose argument is one of the table's keys (or an item of
    one, ``"key[i]"``) is re-raised as a :class:`ConfigError` naming the dotted
    key and the value given in the table.

    Raises:
        ConfigError: unknown key, missing required key, or invalid value.
    """
    parameters = inspect.signature(factory).parameters
    table.reject_unknown(set(parameters) | set(ignore))
    for name, parameter in parameters.items():
        if parameter.default is inspect.Parameter.empty and name not in converted:
            table.raw(name)  # raises "missing key"
    arguments = {k: v for k, v in table.data.items() if k not in ignore} | converted
    try:
        return factory(**arguments)
    except InputError as exc:
        key = exc.argument.split("[", 1)[0].split(".", 1)[0]
        if key not in arguments:
            raise
        error = ConfigError(table.path, table.key(exc.argument), _message(exc))
        error.value = table.data.get(key, arguments[key])
        raise error from None
