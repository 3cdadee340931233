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


#: the bundled folders of experiment files addressable as ``FOLDER/NAME``
EXPERIMENT_FOLDERS = ("scenarios",)


def bundled_experiments() -> list[str]:
    """The names of the bundled experiment files (``paper``, ...; the scenario suite's
    as ``scenarios/NAME``), sorted."""
    folder = configs_folder()
    if folder is None:
        return []
    names = [p.stem for p in folder.glob("*.toml")]
    for sub in EXPERIMENT_FOLDERS:
        names += [f"{sub}/{p.stem}" for p in (folder / sub).glob("*.toml")]
    return sorted(names)


def resolve_config(text: str) -> str:
    """The experiment file of a ``CONFIG`` argument: ``text`` itself if it is an existing
    path or looks like one (a folder or a suffix in it); else the bundled experiment
    of that name (``paper`` -> ``.../configs/paper.toml``; a scenario of the suite as
    ``scenarios/one-wheel-ice-1``); else ``text`` unchanged, for the loader to report
    as a missing file."""
    path = Path(text)
    bundled_folder = len(path.parts) == 2 and path.parts[0] in EXPERIMENT_FOLDERS
    if path.exists() or path.suffix or (len(path.parts) != 1 and not bundled_folder):
        return text
    folder = configs_folder()
    if folder is not None and (folder / f"{text}.toml").is_file():
        return str(folder / f"{text}.toml")
    return text
