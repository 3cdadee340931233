"""The optional dependencies, by extra of pyproject.toml, and the one check of them.

``pip install pcv-allocator`` installs what runs on a vehicle (the core, the wire
codec and the Zenoh service). The rest comes with an extra::

    [sim]     dartpy                    the DART plant: pcv compare, run, plant
    [plot]    matplotlib                figures: pcv compare, pcv plot
    [record]  mcap, mcap-protobuf       recordings: pcv record, replay, plot, --record
    [campaign] ray, pyarrow             experiment campaigns: pcv campaign
    [test]    casadi, quadprog, ...     the symbolic kinematics, the reference QP solver

A module that imports an optional dependency does it inside :func:`needs_extra`, a
command that needs one calls :func:`require_extra` before it starts; either way a
missing package raises :class:`~allocator.errors.MissingExtraError`, whose one-line
message names the extra to install.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Iterator

from allocator.errors import MissingExtraError

#: the top-level modules each extra brings (the ones the code imports)
EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "sim": ("dartpy",),
    "plot": ("matplotlib",),
    "record": ("mcap", "mcap_protobuf"),
    "campaign": ("ray", "pyarrow"),
    "test": ("casadi", "quadprog"),
}


def extra_of(module: str) -> str | None:
    """The extra that brings the top-level ``module``, None if none does."""
    top = module.partition(".")[0]
    return next((extra for extra, modules in EXTRA_MODULES.items() if top in modules), None)


@contextlib.contextmanager
def needs_extra(extra: str, needed_by: str) -> Iterator[None]:
    """Imports inside it that fail because a module of ``extra`` is not installed
    raise :class:`~allocator.errors.MissingExtraError` (``needed_by`` names what
    needs it); any other import error passes unchanged.

    ::

        with needs_extra("sim", "pcv_sim.dart_plant"):
            import dartpy as dart
    """
    modules = EXTRA_MODULES[extra]
    try:
        yield
    except ModuleNotFoundError as exc:
        if (exc.name or "").partition(".")[0] not in modules:
            raise
        raise MissingExtraError(needed_by, extra) from exc


def require_extra(extra: str, needed_by: str) -> None:
    """Import the modules of ``extra`` (cheap once loaded).

    Raises:
        MissingExtraError: one is not installed, e.g. ``pcv compare needs the [sim]
            extra: pip install 'pcv-allocator[sim]'``.
    """
    for module in EXTRA_MODULES[extra]:
        with needs_extra(extra, needed_by):
            importlib.import_module(module)
