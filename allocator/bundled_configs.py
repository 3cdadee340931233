"""The configs shipped with the package, addressable by name: ``pcv compare paper`` runs
the bundled ``paper.toml`` wherever pcv-allocator is installed; a path still works.

The repository's ``configs/`` folder ships in the wheel as ``allocator/configs``
(an ``install(DIRECTORY ...)`` in CMakeLists.txt); in a checkout (and an
editable install) it is the ``configs/`` beside the ``allocator`` package.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def configs_folder() -> Path | None:
    """The bundled ``configs/`` folder: the installed one, else the checkout's; None if
    neither exists."""
    for folder in (_PACKAGE / "configs", _PACKAGE.parent / "configs"):
        if folder.is_dir():
            return folder
    return None


def bundled_experiments() -> list[str]:
    """The names of the bundled experiment files (``paper``, ...), sorted."""
    folder = configs_folder()
    return sorted(p.stem for p in folder.glob("*.toml")) if folder is not None else []


def resolve_config(text: str) -> str:
    """The experiment file of a ``CONFIG`` argument: ``text`` itself if it is an existing
    path or looks like one (a folder or a suffix in it); else the bundled experiment
    of that name (``paper`` -> ``.../configs/paper.toml``); else ``text`` unchanged, for
    the loader to report as a missing file."""
    path = Path(text)
    if path.exists() or path.suffix or len(path.parts) != 1:
        return text
    folder = configs_folder()
    if folder is not None and (folder / f"{text}.toml").is_file():
        return str(folder / f"{text}.toml")
    return text
