"""Campaign files: scenarios x seeds x modes x parameter sets, validated into run specs.

A campaign file (TOML, docs/campaigns.md) names experiment files (a list, globs
allowed, relative to the campaign file), the seeds, the modes, an optional duration
override and optional parameter axes over any setting of the experiment files, by
its dotted key::

    name = "paper-seeds"
    experiments = ["../paper.toml"]
    seeds = 10                           # seeds 0..9, or a list: [1, 5, 7]
    modes = ["naive", "pd", "pinv", "qp"]
    duration = 100.0                     # [s], optional (default: each file's)
    timeout = 1800.0                     # [s] per run, optional

    [parameters]                         # optional
    sampling = "grid"                    # every combination; or "random" (samples, seed)
    [parameters.axes]
    controller.qp.slip = [5.0, 20.0, 80.0]

Every run is validated here, before any run starts: a parameter value is written
into the experiment file's table at its key and the result goes through
:func:`sim.experiment.experiment_from_table`, so a bad value fails as it would in the
experiment file, named with the campaign file and the axis.
"""

from __future__ import annotations

import copy
import dataclasses
import glob
import hashlib
import itertools
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from allocator.config import Table, read_toml
from allocator.errors import ConfigError
from allocator.validation import MAX_DURATION, NAME_PATTERN
from sim.experiment import Experiment, experiment_from_table
from sim.oracle import SIM_MODES

#: per-run timeout when the file sets none [s]
DEFAULT_TIMEOUT = 1800.0
#: at most this many runs in one campaign (a typo in a grid should not queue millions)
MAX_RUNS = 100_000
#: keys a parameter axis may not set: the campaign's own axes and the run's identity
RESERVED_KEYS = ("seed", "duration", "modes", "name")
SAMPLINGS = ("grid", "random")


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: a mode of an experiment, at a seed and a parameter set.

    Attributes:
        scenario: the experiment's name.
        config: the experiment file.
        seed: the run's seed (terrain and encoder noise, :meth:`sim.plant.Plant.reset`).
        mode: the controller mode.
        parameters: dotted key -> value, the parameter set (empty without axes).
        experiment: the validated experiment with the seed, the duration and the
            parameters applied (shipped to the worker by value).
    """

    scenario: str
    config: str
    seed: int
    mode: str
    parameters: Mapping[str, Any]
    experiment: Experiment = field(repr=False)

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return self.experiment.duration

    @property
    def parameters_json(self) -> str:
        """The parameter set as canonical JSON (sorted keys), its column in the table."""
        return canonical_parameters(self.parameters)

    @property
    def run_id(self) -> str:
        """A stable id of the run (16 hex digits): the same scenario, seed, mode,
        duration and parameters give the same id, which ``--resume`` looks up."""
        key = json.dumps(
            [self.scenario, self.seed, self.mode, repr(self.duration), self.parameters_json]
        )
        return hashlib.sha256(key.encode()).hexdigest()[:16]


def canonical_parameters(parameters: Mapping[str, Any]) -> str:
    """``parameters`` as JSON with sorted keys (``{}`` for none)."""
    return json.dumps(dict(parameters), sort_keys=True)


@dataclass(frozen=True)
class Axis:
    """One parameter axis.

    Attributes:
        key: the dotted key of the setting, e.g. ``controller.qp.slip``.
        values: the values of a grid axis (or those a random sample picks from).
        low, high: the bounds of a random axis drawn uniformly (``values`` empty).
        log: draw ``log(x)`` uniformly instead of ``x`` (``low > 0``).
        integer: round each draw to an int.
    """

    key: str
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False

    def draw(self, rng: np.random.Generator) -> Any:
        """One random value of the axis."""
        if self.values:
            return self.values[int(rng.integers(len(self.values)))]
        assert self.low is not None and self.high is not None
        if self.log:
            value = math.exp(rng.uniform(math.log(self.low), math.log(self.high)))
        else:
            value = float(rng.uniform(self.low, self.high))
        return round(value) if self.integer else value


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file.

    Attributes:
        name: the campaign's name (it names ``results/campaigns/<name>/``).
        path: the file.
        experiments: the experiment files, in order.
        seeds: the seeds of every run.
        modes: the modes, or None for each experiment's own.
        duration: the simulated time of every run [s], or None for each file's.
        timeout: wall time allowed to one run [s].
        axes: the parameter axes.
        parameter_sets: the parameter sets (``[{}]`` without axes).
        runs: every run, in order: scenario, parameter set, seed, mode.
    """

    name: str
    path: str
    experiments: tuple[str, ...]
    seeds: tuple[int, ...]
    modes: tuple[str, ...] | None
    duration: float | None
    timeout: float
    axes: tuple[Axis, ...]
    parameter_sets: tuple[dict[str, Any], ...]
    runs: tuple[RunSpec, ...]

    @property
    def scenarios(self) -> tuple[str, ...]:
        """The experiments' names, in order."""
        return tuple(dict.fromkeys(run.scenario for run in self.runs))


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file and every run it names.

    Raises:
        ConfigError: naming the campaign file (or the experiment file), the dotted key
            and the bad value.
    """
    root = read_toml(path)
    root.reject_unknown(
        {"name", "experiments", "seeds", "modes", "duration", "timeout", "parameters"}
    )
    name = root.string("name", Path(path).stem)
    if not NAME_PATTERN.fullmatch(name) or set(name) == {"."}:
        raise root.error(
            "name",
            f"must match {NAME_PATTERN.pattern} (it names the results folder), not . or ..",
            name,
        )
    files = _experiment_files(root)
    seeds = _seeds(root)
    modes = _modes(root)
    duration = (
        root.number("duration", low=0.0, strict_low=True, high=MAX_DURATION)
        if "duration" in root
        else None
    )
    timeout = root.positive("timeout", DEFAULT_TIMEOUT)
    axes, parameter_sets = _parameters(root)
    runs: list[RunSpec] = []
    names: dict[str, str] = {}
    for file in files:
        data = read_toml(file)
        for parameters in parameter_sets:
            experiment = _experiment_with(root, data, parameters)
            if duration is not None:
                experiment = experiment.with_duration(duration)
            if names.setdefault(experiment.name, file) != file:
                raise root.error(
                    "experiments",
                    f"two experiments named {experiment.name!r} ({names[experiment.name]}, "
                    f"{file}): a scenario's name identifies its runs",
                )
            for seed in seeds:
                seeded = dataclasses.replace(experiment, seed=seed)
                for mode in modes or experiment.modes:
                    runs.append(RunSpec(experiment.name, file, seed, str(mode), parameters, seeded))
            if len(runs) > MAX_RUNS:
                raise root.error("parameters", f"more than {MAX_RUNS} runs")
    return Campaign(
        name=name,
        path=str(path),
        experiments=tuple(files),
        seeds=seeds,
        modes=modes,
        duration=duration,
        timeout=timeout,
        axes=axes,
        parameter_sets=parameter_sets,
        runs=tuple(runs),
    )


def _experiment_files(root: Table) -> list[str]:
    """The files of ``experiments`` (paths or globs relative to the campaign file)."""
    patterns = root.raw("experiments")
    if isinstance(patterns, str):
        patterns = [patterns]
    if (
        not isinstance(patterns, list)
        or not patterns
        or not all(isinstance(p, str) and p for p in patterns)
    ):
        raise root.error(
            "experiments", "must be a file, a glob or a non-empty list of them", patterns
        )
    base = Path(root.path).parent
    files: list[str] = []
    for pattern in patterns:
        full = str(base / pattern)
        if glob.has_magic(pattern):
            found = sorted(glob.glob(full))
            if not found:
                raise root.error("experiments", f"no experiment file matches {full}", pattern)
        elif not Path(full).is_file():
            raise root.error("experiments", f"no such file: {full}", pattern)
        else:
            found = [full]
        files += [f for f in found if f not in files]
    return files


def _seeds(root: Table) -> tuple[int, ...]:
    value = root.raw("seeds", 1)
    if isinstance(value, int) and not isinstance(value, bool):
        if not 1 <= value <= MAX_RUNS:
            raise root.error("seeds", f"a count must be in [1, {MAX_RUNS}]", value)
        return tuple(range(value))
    if (
        not isinstance(value, list)
        or not value
        or any(type(s) is not int or s < 0 for s in value)
        or len(set(value)) != len(value)
    ):
        raise root.error(
            "seeds", "must be a count (seeds 0..N-1) or a list of distinct integers >= 0", value
        )
    return tuple(value)


def _modes(root: Table) -> tuple[str, ...] | None:
    if "modes" not in root:
        return None
    modes = root.raw("modes")
    if (
        not isinstance(modes, list)
        or not modes
        or any(m not in SIM_MODES for m in modes)
        or len(set(modes)) != len(modes)
    ):
        raise root.error(
            "modes", f"must be a list of distinct modes among {', '.join(SIM_MODES)}", modes
        )
    return tuple(modes)


def _parameters(root: Table) -> tuple[tuple[Axis, ...], tuple[dict[str, Any], ...]]:
    """The axes of ``[parameters]`` and the parameter sets they span."""
    table = root.table("parameters", required=False)
    if not table.data:
        return (), ({},)
    table.reject_unknown({"sampling", "samples", "seed", "axes"})
    sampling = table.string("sampling", "grid", choices=SAMPLINGS)
    axes_table = table.table("axes")
    axes = tuple(_axes(axes_table, "", sampling))
    if not axes:
        raise table.error("axes", "has no axis (a dotted key = a list of values)")
    if sampling == "grid":
        for key in ("samples", "seed"):
            if key in table:
                raise table.error(key, 'only for sampling = "random"', table.raw(key))
        size = math.prod(len(axis.values) for axis in axes)
        if size > MAX_RUNS:
            raise table.error("axes", f"the grid has {size} points, more than {MAX_RUNS}")
        sets = tuple(
            dict(zip((a.key for a in axes), values, strict=True))
            for values in itertools.product(*(axis.values for axis in axes))
        )
    else:
        samples = table.integer("samples", low=1)
        if samples > MAX_RUNS:
            raise table.error("samples", f"must be at most {MAX_RUNS}", samples)
        rng = np.random.default_rng(table.integer("seed", 0, low=0))
        sets = tuple({axis.key: axis.draw(rng) for axis in axes} for _ in range(samples))
    return axes, sets


_RANGE_KEYS = {"low", "high", "log", "integer"}


def _axes(table: Table, prefix: str, sampling: str) -> Iterator[Axis]:
    """The leaves of ``[parameters.axes]``: ``a.b.c = [values]`` (a bare dotted key is a
    nested table in TOML, a quoted one a single key: both name ``a.b.c``), or for random
    sampling ``a.b.c = {low = 1.0, high = 10.0}`` (``log``, ``integer`` optional)."""
    for name, value in table.data.items():
        key = f"{prefix}{name}"
        if isinstance(value, dict) and "low" in value and "high" in value:
            if sampling != "random":
                raise table.error(
                    name, 'a range {low, high} needs sampling = "random"; a grid takes a list'
                )
            _check_axis_key(table, name, key)
            yield _range_axis(table.table(name), key)
        elif isinstance(value, dict):
            yield from _axes(table.table(name), f"{key}.", sampling)
        elif isinstance(value, list) and value:
            _check_axis_key(table, name, key)
            yield Axis(key, tuple(value))
        else:
            raise table.error(
                name,
                "must be a non-empty list of values"
                + (" or a range {low, high}" if sampling == "random" else ""),
                value,
            )


def _range_axis(table: Table, key: str) -> Axis:
    table.reject_unknown(_RANGE_KEYS)
    low, high = table.number("low"), table.number("high")
    if high <= low:
        raise table.error("high", f"must be > low ({low:g})", high)
    log = table.boolean("log", False)
    if log and low <= 0.0:
        raise table.error("low", "must be > 0 with log = true", low)
    return Axis(key, low=low, high=high, log=log, integer=table.boolean("integer", False))


def _check_axis_key(table: Table, name: str, key: str) -> None:
    if key.split(".", 1)[0] in RESERVED_KEYS:
        raise table.error(
            name,
            f"{key.split('.', 1)[0]} is not a parameter: the campaign's own keys "
            "(seeds, duration, modes) set it, and a scenario's name identifies it",
        )


def _experiment_with(root: Table, data: Table, parameters: Mapping[str, Any]) -> Experiment:
    """The experiment of file ``data`` with ``parameters`` written at their keys.

    Raises:
        ConfigError: a key that cannot be set, or a value the experiment rejects, named
            as the campaign's axis (``parameters.axes.<key>``) with the experiment's
            reason; any other error of the experiment file as it is.
    """
    tree = copy.deepcopy(data.data)
    for key, value in parameters.items():
        _set(tree, key, value, root, data.path)
    try:
        return experiment_from_table(Table(tree, data.path, ""))
    except ConfigError as exc:
        axis = next((k for k in parameters if _related(k, exc.key)), None)
        if axis is None:
            raise
        reason = str(exc).removeprefix(f"{exc.path}: {exc.key}: ")
        error = ConfigError(
            root.path,
            f"parameters.axes.{axis}",
            f"as {exc.key} of {data.path}: {reason}",
        )
        error.value = parameters[axis]
        raise error from None


def _related(axis: str, key: str) -> bool:
    """Whether an error at dotted ``key`` is about the setting ``axis`` (the same key,
    inside it, or the table holding it)."""
    return axis == key or key.startswith(axis + ".") or axis.startswith(key + ".")


def _set(tree: dict, key: str, value: Any, root: Table, file: str) -> None:
    """Write ``value`` at the dotted ``key`` of ``tree`` (missing tables are created; an
    integer part indexes an array of tables, e.g. ``terrain.models.1.mu_high``)."""
    node: Any = tree
    parts = key.split(".")
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, dict):
            if last:
                node[part] = copy.deepcopy(value)
            else:
                node = node.setdefault(part, {})
        elif isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(
                    root.path,
                    f"parameters.axes.{key}",
                    f"{'.'.join(parts[:depth])} of {file} is an array of {len(node)}: "
                    f"{where} must index it from 0",
                )
            if last:
                node[int(part)] = copy.deepcopy(value)
            else:
                node = node[int(part)]
        else:
            raise ConfigError(
                root.path,
                f"parameters.axes.{key}",
                f"{'.'.join(parts[:depth])} of {file} is a value, not a table",
            )


def runs_left(runs: Sequence[RunSpec], done: set[str]) -> list[RunSpec]:
    """The runs whose :attr:`RunSpec.run_id` is not in ``done``, in order."""
    return [run for run in runs if run.run_id not in done]
