"""Exception tree of pcv-allocator.

Every error raised by the library derives from :class:`PcvError`, and also from
the builtin it specializes (``ValueError``, ``KeyError``) so callers may catch
either. Numeric layers (the solvers) do not raise: they return a status.
"""

from __future__ import annotations


class PcvError(Exception):
    """Base of every error raised by pcv-allocator."""


class InputError(PcvError, ValueError):
    """An argument has the wrong shape, a non-finite entry or an invalid value.

    Attributes:
        argument: Name of the offending argument, as the caller spelled it.
    """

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

    def __init__(self, path: str, key: str, message: str, value: object = None):
        self.path, self.key, self.value = path, key, value
        shown = "" if value is None else f" (got {value!r})"
        super().__init__(f"{path}: {key}: {message}{shown}")


class UnknownModeError(PcvError, ValueError):
    """An allocation mode name that is not registered."""


class UnknownSolverError(PcvError, ValueError):
    """A QP backend name that is unknown or whose package is not installed."""


class MessageError(PcvError, ValueError):  """A payload that is not a valid wire message."""


class RecordingError(PcvError, ValueError):
    """A recording that cannot be written or read: not MCAP, no pcv messages, a
    missing attachment, a bad argument."""


class ServiceRunError(PcvError, RuntimeError):
    """A run over Zenoh failed: a node process failed or timed out."""


class DriveError(PcvError, RuntimeError):
    """``pcv drive`` could not complete: the node did not answer or refused the trajectory."""


class MissingExtraError(PcvError, ImportError):
    """A feature needs an optional dependency that is not installed; the message names
    the extra of pyproject.toml that brings it (:mod:`allocator.extras`).

    Attributes:
        extra: the extra, e.g. ``"sim"``; needed_by: the feature, e.g. ``"pcv compare"``.
    """

    def __init__(self, needed_by: str, extra: str):
        self.needed_by, self.extra = needed_by, extra
        super().__init__(f"{needed_by} needs the [{extra}] extra: "
                         f"pip install 'pcv-allocator[{extra}]'")
