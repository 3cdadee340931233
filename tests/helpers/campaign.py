"""Small campaigns for the tests of :mod:`pcv_sim.campaign` and ``pcv campaign``: the
paper's scenario and a flat copy of it (uniform ground, no encoder noise: nothing the
seed drives), a few seeds, two modes, a second or two simulated."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tests.helpers import PAPER, VEHICLE_PATH


def flat_experiment(folder: Path, name: str = "flat") -> Path:
    """The paper's scenario without its ``[terrain]`` (uniform ground, mu = 1): the same
    run for every seed."""
    text = PAPER.read_text()
    text = text[: text.index("[terrain]")]
    text = text.replace('name = "paper"', f'name = "{name}"')
    text = text.replace(
        'vehicle = "vehicles/paper-4pcv.toml"', f"vehicle = {json.dumps(str(VEHICLE_PATH))}"
    )
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def _toml(value: Any) -> str:
    return json.dumps(value)  # the values used here (numbers, strings, lists) read the same


def write_campaign(
    folder: Path, name: str = "small", axes: dict[str, list] | None = None, **keys: Any
) -> Path:
    """A campaign file in ``folder``: by default the paper and its flat copy, 2 seeds,
    pinv and qp, 1 s simulated; ``keys`` replace or add top-level keys, ``axes`` are
    grid axes (dotted key -> values)."""
    flat = flat_experiment(folder)
    settings: dict[str, Any] = {
        "name": name,
        "experiments": [str(PAPER), str(flat)],
        "seeds": 2,
        "modes": ["pinv", "qp"],
        "duration": 1.0,
    } | keys
    lines = [f"{key} = {_toml(value)}" for key, value in settings.items()]
    if axes:
        lines += ["[parameters.axes]", *(f'"{k}" = {_toml(v)}' for k, v in axes.items())]
    path = folder / "campaign.toml"
    path.write_text("\n".join(lines) + "\n")
    return path
