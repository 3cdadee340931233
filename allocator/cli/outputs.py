"""Where the ``pcv`` commands write: output paths checked before any work starts, and
the results folders of ``pcv compare`` / ``pcv run``, never overwritten silently.

- An output file (``--json FILE``, ``--record FILE``, ``pcv record FILE``, ...) must
  not be a folder, its folder must be creatable and writable, and an existing file is
  refused unless ``--force`` (:func:`output_file`).
- An output folder (``--out DIR``) must not be a file, must be creatable and writable,
  and a folder that already holds files is refused unless ``--force``
  (:func:`output_folder`).
- Without ``--out``, ``pcv compare`` and ``pcv run`` write a new folder
  ``results/<name>/<YYYYmmdd-HHMMSS>/`` per run and point the link
  ``results/<name>/latest`` at it (:func:`new_results_folder`): a later run of the same
  config, e.g. a 5 s docs example, never replaces the 100 s results.

Each refusal is an :class:`~allocator.errors.InputError` naming the option and the path
(``pcv: error: --out: README.md is a file, not a folder``, exit code 2).
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from pathlib import Path

from allocator.errors import InputError

log = logging.getLogger("pcv")

#: the link to the newest run's folder in ``results/<name>/``
LATEST = "latest"


def _check_creatable(option: str, path: Path) -> None:
    """``path`` can be created (or written into) by this process: its first existing
    ancestor is a writable folder."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(option, f"cannot create {path}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(option, f"cannot write in {existing}/ (permission denied)")


def output_file(option: str, text: str, force: bool = False) -> Path:
    """The file ``text`` of ``option``, checked: not a folder, creatable, and not an
    existing file unless ``force``.

    Raises:
        InputError: it is a folder, cannot be created, or exists (without ``force``).
    """
    path = Path(text)
    if path.is_dir():
        raise InputError(option, f"{text} is a folder, not a file")
    if path.exists() and not force:
        raise InputError(option, f"{text} exists; pass --force to overwrite it")
    _check_creatable(option, path.parent)
    return path


def output_folder(option: str, text: str, force: bool = False) -> Path:
    """The folder ``text`` of ``option``, checked: not a file, creatable, and empty (or
    new) unless ``force``.

    Raises:
        InputError: it is a file, cannot be created, or holds files (without ``force``).
    """
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise InputError(option, f"{text} is a file, not a folder")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise InputError(
            option,
            f"{text}/ already holds files; pass --force to overwrite them, or choose another",
        )
    _check_creatable(option, path)
    return path


def results_base(name: str, root: str | Path = "results") -> Path:
    """``results/<name>``, checked to be creatable (before the run: the run's folder
    itself is made by :func:`new_results_folder` once there is something to write).

    Raises:
        InputError: ``results/<name>`` is a file or cannot be created.
    """
    base = Path(root) / name
    if base.exists() and not base.is_dir():
        raise InputError("--out", f"the default results folder {base} is a file, not a folder")
    _check_creatable("--out", base)
    return base


def new_results_folder(base: Path, now: float | None = None) -> Path:
    """A new folder ``base/<YYYYmmdd-HHMMSS>`` (local time; ``-2``, ``-3``, ... when a run
    of the same second exists), and ``base/latest`` pointed at it (a relative symlink,
    replaced atomically; where symlinks are not allowed, the name is written into a
    file ``base/latest`` instead)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    base.mkdir(parents=True, exist_ok=True)
    folder, n = base / stamp, 1
    while True:
        try:
            folder.mkdir()
            break
        except FileExistsError:
            n += 1
            folder = base / f"{stamp}-{n}"
    latest, staging = base / LATEST, base / f".{LATEST}-{os.getpid()}"
    with contextlib.suppress(FileNotFoundError):
        staging.unlink()
    try:
        staging.symlink_to(folder.name, target_is_directory=True)
    except OSError:  # no symlinks here (e.g. Windows without the privilege)
        staging.write_text(folder.name + "\n")
    if latest.is_dir() and not latest.is_symlink():
        log.warning("%s is a folder, not a link: not pointed at %s", latest, folder.name)
        staging.unlink()
    else:
        os.replace(staging, latest)
    return folder
