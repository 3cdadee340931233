"""Exception tree of pcv-allocator (and of its test bench, ``pcv_sim``).

Every error raised by the project derives from :class:`PcvError`, and also from
the builtin it specializes (``ValueError``, ``RuntimeError``, ``TimeoutError``,
``ConnectionError``) so callers may catch either. Numeric layers (the solvers) do
not raise: they return a status.

Each class carries the exit code of the ``pcv`` command that ends with it
(:attr:`PcvError.exit_code`, docs/api.md "Errors and exit codes")::

    class                   builtin         exit  when
    PcvError                Exception       1     a runtime failure (the default)
    +-- InputError          ValueError      2     a bad argument or value
    +-- ConfigError         ValueError      2     a bad configuration file
    +-- UnknownModeError    ValueError      2     an unknown allocation mode
    +-- UnknownSolverError  ValueError      2     an unknown or missing QP backend
    +-- MessageError        ValueError      2     a payload that is not a valid message
    +-- RecordingError      ValueError      2     a recording that cannot be read or written
    +-- PlantError          RuntimeError    1     e.g. the simulation diverged
    +-- ServiceRunError     RuntimeError    1     a run over Zenoh failed
    +-- WorkerError         RuntimeError    1     a worker process ended without a result
    +-- RunTimeoutError     TimeoutError    1     a campaign's run went past its wall-time budget
    +-- NodeNotAnswering    TimeoutError    3     no node answered in time
    |   +-- DriveError                            ``pcv drive``: no answer, no confirmation
    |   `-- ReplayClientError                     ``pcv replay --to-node``: frames unanswered
    +-- SessionOpenError    ConnectionError 3     a Zenoh session cannot connect or listen
    `-- EngineError         ConnectionError 3     ``pcv campaign``: Ray cannot be started or joined

Every error pickles (a ``pcv compare`` worker's error reaches the parent intact):
it is restored from its message and attributes, without calling ``__init__``
again, whose signature may differ from ``args``.

Values formatted into an error message or a log line go through :func:`shown` (a
repr) or :func:`shown_text` (a str): at most :data:`MAX_SHOWN` characters, so a
5 MB vehicle id or a 200 MB list costs a line, not megabytes of log (issue 14).
"""

from __future__ import annotations

from typing import Any

#: exit codes of the ``pcv`` command
EXIT_RUNTIME = 1
EXIT_USAGE = 2
EXIT_UNREACHABLE = 3
EXIT_INTERRUPTED = 130

#: [characters] longest value shown in an error message or a log line (:func:`shown`)
MAX_SHOWN = 200
#: [entries] of a list, tuple or set shown before :func:`shown` cuts it
_MAX_ENTRIES = 32


def shown_text(text: str, limit: int = MAX_SHOWN) -> str:
    """``text`` itself if it has at most ``limit`` characters, else its first ``limit``
    characters and ``"... (<n> chars)"``."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} chars)"


def shown(value: object, limit: int = MAX_SHOWN) -> str:
    """``repr(value)`` for an error message or a log, at most ``limit`` characters
    (plus the length note of :func:`shown_text`). Identical to ``repr`` for values
    whose repr is short; a long str, bytes or sequence is cut before it is formatted
    (the repr of a 200 MB list is never built)."""
    if isinstance(value, str | bytes | bytearray) and len(value) > limit:
        unit = "chars" if isinstance(value, str) else "bytes"
        return f"{value[:limit]!r}... ({len(value)} {unit})"
    if isinstance(value, list | tuple) and len(value) > _MAX_ENTRIES:
        head = ", ".join(shown(item, limit) for item in value[:_MAX_ENTRIES])
        return shown_text(f"[{head}, ...] ({len(value)} entries)", limit)
    try:
        text = repr(value)
    except Exception as exc:  # a broken __repr__ must not hide the error being reported
        text = f"<{type(value).__name__}: repr failed: {type(exc).__name__}>"
    return shown_text(text, limit)


def _restore(cls: type, args: tuple) -> PcvError:
    """An instance of ``cls`` with ``args``, without calling its ``__init__`` (the
    attributes follow through ``__setstate__``)."""
    error = cls.__new__(cls, *args)
    error.args = args
    return error


class PcvError(Exception):
    """Base of every error raised by pcv-allocator.

    Attributes:
        exit_code: the ``pcv`` command's exit code when it ends with this error
            (class attribute): 2 a user mistake, 1 a runtime failure, 3 a node or
            hub that cannot be reached.
    """

    exit_code: int = EXIT_RUNTIME

    def __reduce__(self) -> tuple[Any, ...]:
        return _restore, (type(self), self.args), self.__dict__ or None


class InputError(PcvError, ValueError):
    """An argument has the wrong shape, a non-finite entry or an invalid value.

    Attributes:
        argument: Name of the offending argument, as the caller spelled it.
    """

    exit_code = EXIT_USAGE

    def __init__(self, argument: str, message: str):
        self.argument = argument
        super().__init__(f"{argument}: {message}")


class ConfigError(PcvError, ValueError):
    """A configuration file is missing a key or holds a bad value.

    Attributes:
        path: The file (or "<dict>" for in-memory configs).
        key: Dotted key, e.g. ``geometry.wheel_radius``.
        value: The offending value (None when the key is missing).
    """

    exit_code = EXIT_USAGE

    def __init__(self, path: str, key: str, message: str, value: object = None):
        self.path, self.key, self.value = path, key, value
        got = "" if value is None else f" (got {shown(value)})"
        super().__init__(f"{path}: {key}: {message}{got}")


class UnknownModeError(PcvError, ValueError):
    """An allocation mode name that is not registered."""

    exit_code = EXIT_USAGE


class UnknownSolverError(PcvError, ValueError):
    """A QP backend name that is unknown or whose package is not installed."""

    exit_code = EXIT_USAGE


class MessageError(PcvError, ValueError):
    """A payload that is not a valid wire message."""

    exit_code = EXIT_USAGE


class RecordingError(PcvError, ValueError):
    """A recording that cannot be written or read: not MCAP, no pcv messages, a
    missing attachment, a bad argument."""

    exit_code = EXIT_USAGE


class PlantError(PcvError, RuntimeError):
    """The plant cannot do what was asked: not reset yet, already closed, or the
    simulated state became non-finite (raised by ``pcv_sim``)."""


class ServiceRunError(PcvError, RuntimeError):
    """A run over Zenoh failed: a node process failed or timed out."""


class WorkerError(PcvError, RuntimeError):
    """A worker process of ``pcv compare`` ended without a result (killed, crashed),
    or failed with an error that could not be sent back to the parent."""


class RunTimeoutError(PcvError, TimeoutError):
    """A campaign's run used up its wall time (``pcv campaign``'s ``timeout``); the run
    becomes a ``timeout`` row of the table (:mod:`pcv_sim.campaign.tasks`)."""


class NodeNotAnswering(PcvError, TimeoutError):
    """No allocator node answered within the time allowed."""

    exit_code = EXIT_UNREACHABLE


class DriveError(NodeNotAnswering):
    """``pcv drive`` could not complete: the node did not answer, or did not confirm
    the trajectory."""


class ReplayClientError(NodeNotAnswering):
    """The node did not answer (no node, or it rejects every frame)."""


class SessionOpenError(PcvError, ConnectionError):
    """A Zenoh session could not be opened: nothing listens on its connect
    endpoints, the hub refused its credentials, or its listen endpoint is taken.

    Attributes:
        endpoints: the session's connect endpoints (its listen endpoints when it
            only listens).
    """

    exit_code = EXIT_UNREACHABLE

    def __init__(self, message: str, endpoints: tuple[str, ...] = ()):
        self.endpoints = tuple(endpoints)
        super().__init__(message)


class MissingExtraError(PcvError, ImportError):
    """A feature needs an optional dependency that is not installed; the message names
    the extra of pyproject.toml that brings it (:mod:`allocator.extras`).

    Attributes:
        extra: the extra, e.g. ``"sim"``; needed_by: the feature, e.g. ``"pcv compare"``.
    """

    exit_code = EXIT_USAGE

    def __init__(self, needed_by: str, extra: str):
        self.needed_by, self.extra = needed_by, extra
        super().__init__(
            f"{needed_by} needs the [{extra}] extra: pip install 'pcv-allocator[{extra}]'"
        )


class EngineError(PcvError, ConnectionError):
    """``pcv campaign``'s engine: a local Ray that cannot start or would listen beyond
    loopback, or a Ray cluster that cannot be joined (:mod:`pcv_sim.campaign.tasks`)."""

    exit_code = EXIT_UNREACHABLE
