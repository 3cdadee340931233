"""Reading TOML configuration files into validated values.

A :class:`Table` wraps one TOML table and remembers where it came from, so that
every error names the file, the dotted key and the bad value. Numbers follow the
rules of :mod:`allocator.validation`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from allocator.errors import ConfigError
from allocator.validation import integer_problem, number_problem


def read_toml(path: str | Path) -> Table:
    """Parse a TOML file into a :class:`Table`.

    Raises:
        ConfigError: the file is missing, unreadable (a folder, no permission), not
            UTF-8, not valid TOML, or nested too deeply to parse.
    """
    path = Path(path)
    try:
        with path.open("rb") as stream:
            data = tomllib.load(stream)
    except FileNotFoundError:
        raise ConfigError(str(path), "<file>", "no such file") from None
    except OSError as exc:
        raise ConfigError(str(path), "<file>", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            str(path), "<file>", f"not UTF-8 text: {exc.reason} at byte {exc.start}"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<file>", f"not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(str(path), "<file>", "not valid TOML: nested too deeply") from None
    return Table(data, str(path), "")


class Table:
    """A TOML table with typed, validated accessors."""

    def __init__(self, data: dict, path: str, prefix: str):
        self.data, self.path, self.prefix = data, path, prefix

    def key(self, name: str) -> str:
        """Dotted name of ``name`` inside this table."""
        return f"{self.prefix}{name}"

    def error(self, name: str, message: str, value: object = None) -> ConfigError:
        return ConfigError(self.path, self.key(name), message, value)

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def table(self, name: str, required: bool = True) -> Table:
        """The sub-table ``name`` (an empty one if optional and absent)."""
        if name not in self.data:
            if required:
                raise self.error(name, "missing table")
            return Table({}, self.path, f"{self.key(name)}.")
        value = self.data[name]
        if not isinstance(value, dict):
            raise self.error(name, "must be a table", value)
        return Table(value, self.path, f"{self.key(name)}.")

    def raw(self, name: str, default: Any = ...) -> Any:
        if name not in self.data:
            if default is ...:
                raise self.error(name, "missing key")
            return default
        return self.data[name]

    def number(
        self,
        name: str,
        default: Any = ...,
        *,
        low: float | None = None,
        high: float | None = None,
        strict_low: bool = False,
    ) -> float:
        """A finite float, optionally bounded: ``low <= x <= high`` (``low < x`` if strict)
        (:func:`allocator.validation.number_problem`)."""
        value = self.raw(name, default)
        reason = number_problem(value, low=low, high=high, strict_low=strict_low)
        if reason is not None:
            raise self.error(name, f"must be {reason}", value)
        return float(value)

    def positive(self, name: str, default: Any = ...) -> float:
        return self.number(name, default, low=0.0, strict_low=True)

    def nonnegative(self, name: str, default: Any = ...) -> float:
        return self.number(name, default, low=0.0)

    def integer(self, name: str, default: Any = ..., *, low: int | None = None) -> int:
        """An int (not a bool) ``>= low`` if set (:func:`allocator.validation.integer_problem`)."""
        value = self.raw(name, default)
        reason = integer_problem(value, low=low)
        if reason is not None:
            raise self.error(name, f"must be {reason}", value)
        return value

    def string(
        self, name: str, default: Any = ..., *, choices: tuple[str, ...] | None = None
    ) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, "must be a string", value)
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}", value)
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, "must be true or false", value)
        return value

    def numbers(self, name: str, length: int | None = None, default: Any = ...) -> list[float]:
        """A list of finite floats, of the given length if set."""
        value = self.raw(name, default)
        if not isinstance(value, list) or any(number_problem(v) is not None for v in value):
            raise self.error(name, "must be a list of finite numbers", value)
        if length is not None and len(value) != length:
            raise self.error(name, f"must have {length} entries", value)
        return [float(v) for v in value]

    def reject_unknown(self, known: set[str]) -> None:
        """Raise on any key not in ``known`` (catches typos such as ``wheel_raduis``)."""
        for name in self.data:
            if name not in known:
                raise self.error(name, f"unknown key (expected one of {', '.join(sorted(known))})")
