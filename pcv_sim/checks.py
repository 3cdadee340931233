"""The bridge from the plant side's argument checks to config errors.

Every constructor in ``pcv_sim/`` validates its own arguments with
:mod:`allocator.validation` and raises :class:`~allocator.errors.InputError` naming
the argument. Config tables use the same names as the arguments, so
:func:`build_from_table` turns such an error into a
:class:`~allocator.errors.ConfigError` naming the dotted key and the value.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from allocator.config import Table
from allocator.errors import ConfigError, InputError
from allocator.validation import reason_of

T = TypeVar("T")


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


def build_from_table(
    table: Table, factory: Callable[..., T], *, ignore: tuple[str, ...] = (), **converted: Any
) -> T:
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
        error = ConfigError(table.path, table.key(exc.argument), reason_of(exc))
        error.value = table.data.get(key, arguments[key])
        raise error from None
