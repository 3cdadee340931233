"""Terrain friction models: each wheel's tyre-ground friction coefficient mu.

A model maps (time [s], contact points of the four wheels in the world frame W
[m]) to the four coefficients mu_i [-]; row i is caster i + 1 (the numbering of
``roll_1 .. roll_4``). The plant evaluates the model every physics step and sets
each wheel's friction to the result, on a ground of friction 1: DART uses the
smaller of the two, so values above 1 act as 1. A model that does not constrain
a wheel returns ``inf`` for it ("no opinion"), which is what makes composition
by minimum work: ``MinFriction([PatchFriction(...), RandomWheelFriction(...)])``.

Models:

- :class:`UniformFriction`: one mu everywhere.
- :class:`PatchFriction`: rectangles and discs of given mu over a base mu.
- :class:`RandomWheelFriction`: one wheel's mu is a seeded random smooth signal
  in ``[mu_low, mu_high]`` that changes on the scale of ``correlation_time``.
- :class:`ScriptedFriction`: mu of wheel k becomes v at time t.
- :class:`MinFriction`: the pointwise minimum of several models.
- :class:`MaxFriction`: the pointwise maximum of several models: a random wheel's
  signal kept to where or when another model is 0 (e.g. seeded ice on a patch of
  mu 0 over a base of ``inf``), ``inf`` elsewhere.

Build one from a parsed TOML ``[terrain]`` table with :func:`terrain_from_dict`.
Random models are deterministic functions of (their ``seed``, the seed passed to
:meth:`FrictionModel.reset`), whatever order they are queried in.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from types import UnionType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.config import Table
from allocator.errors import InputError
from allocator.validation import as_integer, as_number, as_numbers, as_wheel, renamed
from pcv_sim.checks import as_table, build_from_table

N_WHEELS = 4
UNCONSTRAINED = math.inf  # mu of a wheel a model says nothing about
_NO_POSITIONS = np.full((N_WHEELS, 2), np.nan)  # given to models that ignore positions
_NO_POSITIONS.flags.writeable = False


def _as_mu(name: str, value: object, allow_inf: bool = False) -> float:
    return as_number(name, value, low=0.0, allow_inf=allow_inf)


class FrictionModel(ABC):
    """Base of the terrain models.

    Attributes:
        uses_position: whether :meth:`evaluate` reads the contact points (the
            plant may skip computing them otherwise).
    """

    uses_position: bool = False

    def reset(self, seed: int | None = None) -> None:  # noqa: B027 (optional hook)
        """Restart the model's random processes (no-op for deterministic models).

        Args:
            seed: the run's seed (a non-negative int), combined with the model's own.
        """

    @abstractmethod
    def evaluate(self, time: float, contact_xy: np.ndarray) -> np.ndarray:
        """Unchecked hot path of :meth:`mu`: same arguments, no validation."""

    def values(self, time: float, contact_xy: list | None) -> list[float]:
        """:meth:`evaluate` on Python values (the plant's per-step call).

        Args:
            time: simulation time [s].
            contact_xy: the four contact points as (x, y) pairs [m], or ``None``
                when :attr:`uses_position` is false.

        Returns:
            the four mu_i as a list of floats.
        """
        points = _NO_POSITIONS if contact_xy is None else np.array(contact_xy, dtype=float)
        return self.evaluate(time, points).tolist()

    def mu(self, time: float, contact_xy: ArrayLike | None) -> NDArray[np.float64]:
        """Friction coefficients of the four wheels.

        Args:
            time: simulation time [s] (negative while the plant settles).
            contact_xy: (4, 2) contact points (x, y) in the world frame [m], row i
                for caster i + 1.

        Returns:
            (4,) mu_i [-], ``inf`` for wheels this model does not constrain.
        """
        time = as_number("time", time)
        try:
            points = np.asarray(contact_xy, dtype=float)
        except (TypeError, ValueError):
            raise InputError("contact_xy", f"must be numeric. Got: {contact_xy!r}") from None
        if points.shape != (N_WHEELS, 2) or not np.all(np.isfinite(points)):
            raise InputError("contact_xy", f"must be a finite (4, 2) array. Got: {points.tolist()}")
        return self.evaluate(time, points)


class _ValuesModel(FrictionModel):
    """A built-in model: :meth:`values` is the implementation (4-element work is
    cheaper on Python floats than in numpy), :meth:`evaluate` wraps it."""

    def evaluate(self, time: float, contact_xy: np.ndarray) -> np.ndarray:
        return np.array(self.values(time, contact_xy.tolist()), dtype=float)

    @abstractmethod
    def values(self, time: float, contact_xy: list | None) -> list[float]:
        """See :meth:`FrictionModel.values`."""


class UniformFriction(_ValuesModel):
    """The same mu for every wheel, everywhere, always.

    Args:
        mu: friction coefficient [-], >= 0.
    """

    def __init__(self, mu: float):
        self.mu_value = _as_mu("mu", mu)

    def values(self, time: float, contact_xy: list | None) -> list[float]:
        return [self.mu_value] * N_WHEELS


class RectanglePatch(NamedTuple):
    """An axis-aligned rectangle of the ground (bounds in W [m], inclusive) with friction mu."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    mu: float

    @classmethod
    def checked(
        cls, x_min: float, x_max: float, y_min: float, y_max: float, mu: float
    ) -> RectanglePatch:
        """Validated constructor: ``x_min < x_max``, ``y_min < y_max``, ``mu >= 0``."""
        x_lo, x_hi = as_number("x_min", x_min), as_number("x_max", x_max)
        y_lo, y_hi = as_number("y_min", y_min), as_number("y_max", y_max)
        if x_hi <= x_lo:
            raise InputError("x_max", f"must exceed x_min = {x_lo}. Got: {x_max!r}")
        if y_hi <= y_lo:
            raise InputError("y_max", f"must exceed y_min = {y_lo}. Got: {y_max!r}")
        return cls(x_lo, x_hi, y_lo, y_hi, _as_mu("mu", mu))

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (x, y) [m] lies in the rectangle."""
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


class CirclePatch(NamedTuple):
    """A disc of the ground (centre (x, y) in W [m], radius [m], inclusive) with friction mu."""

    center: tuple[float, float]
    radius: float
    mu: float

    @classmethod
    def checked(cls, center: Sequence[float], radius: float, mu: float) -> CirclePatch:
        """Validated constructor: ``radius > 0``, ``mu >= 0``."""
        x, y = as_numbers("center", center, 2)
        return cls(
            (x, y),
            as_number("radius", radius, low=0.0, strict_low=True),
            _as_mu("mu", mu),
        )

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (x, y) [m] lies in the disc."""
        dx, dy = x - self.center[0], y - self.center[1]
        return dx * dx + dy * dy <= self.radius * self.radius


Patch = RectanglePatch | CirclePatch


def _checked_items(
    name: str, items: Sequence[Any], kind: type[Any] | UnionType, kind_name: str
) -> tuple[Any, ...]:
    """Re-validate NamedTuple items through their ``checked`` constructor."""
    checked = []
    for i, item in enumerate(items):
        if not isinstance(item, kind):
            raise InputError(f"{name}[{i}]", f"must be a {kind_name}. Got: {item!r}")
        try:
            checked.append(type(item).checked(*item))
        except InputError as exc:
            raise renamed(exc, f"{name}[{i}].{exc.argument}") from None
    return tuple(checked)


class PatchFriction(_ValuesModel):
    """Regions of given friction over a base friction.

    A wheel whose contact point lies in a patch gets that patch's mu; where
    patches overlap, the one listed last wins.

    Args:
        base_mu: friction outside every patch [-] (``inf``: unconstrained).
        patches: :class:`RectanglePatch` / :class:`CirclePatch` values.
    """

    uses_position = True

    def __init__(self, base_mu: float, patches: Sequence[Patch] = ()):
        self.base_mu = _as_mu("base_mu", base_mu, allow_inf=True)
        self.patches = _checked_items(
            "patches", patches, RectanglePatch | CirclePatch, "RectanglePatch or CirclePatch"
        )
        self._tests_of: tuple[Patch, ...] | None = None  # the patches as flat tuples, on first use
        self._tests: list[tuple[Any, ...]]

    def values(self, time: float, contact_xy: list | None) -> list[float]:
        if self._tests_of is not self.patches:
            self._tests_of, self._tests = (
                self.patches,
                [
                    (True, p.center[0], p.center[1], p.radius * p.radius, 0.0, p.mu)
                    if isinstance(p, CirclePatch)
                    else (False, *p)
                    for p in self.patches
                ],
            )
        assert contact_xy is not None  # uses_position: the plant passes the contact points
        mu, base = [], self.base_mu
        for x, y in contact_xy:  # a few points and patches: plain Python is fastest
            value = base
            for circle, a, b, c, d, patch_mu in self._tests:  # the patches' contains()
                if circle:
                    dx, dy = x - a, y - b
                    if dx * dx + dy * dy <= c:
                        value = patch_mu
                elif a <= x <= b and c <= y <= d:
                    value = patch_mu
            mu.append(value)
        return mu


class RandomWheelFriction(_ValuesModel):
    """One wheel's mu as a seeded random, piecewise-smooth signal.

    Knot values ``u_k ~ U(mu_low, mu_high)`` are drawn at times ``k T`` (T the
    correlation time) and joined by smoothstep blends, so that

    .. math::

        \\mu(t) = u_k + (u_{k+1} - u_k)\\, s^2 (3 - 2 s), \\quad
        k = \\lfloor t / T \\rfloor,\\ s = t / T - k

    is continuously differentiable, stays in ``[mu_low, mu_high]`` and is nearly
    uncorrelated beyond a lag of 2 T. Before t = 0 it holds ``u_0``. The other
    wheels are unconstrained (``inf``).

    Args:
        wheel: caster number 1..4.
        mu_low, mu_high: bounds of the signal [-], ``0 <= mu_low <= mu_high``.
        correlation_time: knot spacing T [s], > 0.
        seed: the model's own seed (non-negative int); the run's seed given to
            :meth:`reset` is combined with it.
    """

    _BLOCK = 256  # knots drawn at a time, so knot k is the k-th draw whatever the query order

    def __init__(
        self, wheel: int, mu_low: float, mu_high: float, correlation_time: float, seed: int = 0
    ):
        self.wheel = as_wheel("wheel", wheel)
        self.mu_low = _as_mu("mu_low", mu_low)
        self.mu_high = _as_mu("mu_high", mu_high)
        if self.mu_high < self.mu_low:
            raise InputError("mu_high", f"must be >= mu_low = {self.mu_low}. Got: {mu_high!r}")
        self.correlation_time = as_number(
            "correlation_time", correlation_time, low=0.0, strict_low=True
        )
        self.seed = as_integer("seed", seed, low=0)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        entropy = [self.seed] if seed is None else [self.seed, as_integer("seed", seed, low=0)]
        self._rng = np.random.default_rng(entropy)
        self._knots: list[float] = []

    def knot(self, k: int) -> float:
        """Knot value u_k [-] (k >= 0)."""
        while k >= len(self._knots):
            self._knots.extend(self._rng.uniform(self.mu_low, self.mu_high, self._BLOCK).tolist())
        return self._knots[k]

    def value(self, time: float) -> float:
        """mu(t) of the randomized wheel [-]."""
        if time <= 0.0:
            return self.knot(0)
        phase = time / self.correlation_time
        k = int(phase)
        s = phase - k
        knots = self._knots
        if k + 1 >= len(knots):
            self.knot(k + 1)  # draws the missing blocks into knots
        u0 = knots[k]
        return u0 + (knots[k + 1] - u0) * s * s * (3.0 - 2.0 * s)

    def values(self, time: float, contact_xy: list | None) -> list[float]:
        mu = [UNCONSTRAINED] * N_WHEELS
        mu[self.wheel - 1] = self.value(time)
        return mu


class FrictionEvent(NamedTuple):
    """From ``time`` [s] on, caster ``wheel`` (1..4) has friction ``mu`` [-]."""

    time: float
    wheel: int
    mu: float

    @classmethod
    def checked(cls, time: float, wheel: int, mu: float) -> FrictionEvent:
        """Validated constructor: finite time, wheel 1..4, ``mu >= 0`` (``inf`` allowed)."""
        return cls(
            as_number("time", time), as_wheel("wheel", wheel), _as_mu("mu", mu, allow_inf=True)
        )


class ScriptedFriction(_ValuesModel):
    """Step changes of single wheels' mu at given times.

    Args:
        events: :class:`FrictionEvent` values, in any order; for equal time and
            wheel the one listed last wins.
        initial_mu: every wheel's mu before its first event [-] (``inf``:
            unconstrained).
    """

    def __init__(self, events: Sequence[FrictionEvent], initial_mu: float = UNCONSTRAINED):
        self.initial_mu = _as_mu("initial_mu", initial_mu, allow_inf=True)
        self.events = _checked_items("events", events, FrictionEvent, "FrictionEvent")
        ordered = sorted(enumerate(self.events), key=lambda item: (item[1].time, item[0]))
        self._times: list[list[float]] = [[] for _ in range(N_WHEELS)]
        self._values: list[list[float]] = [[] for _ in range(N_WHEELS)]
        for _, event in ordered:
            self._times[event.wheel - 1].append(event.time)
            self._values[event.wheel - 1].append(event.mu)

    def values(self, time: float, contact_xy: list | None) -> list[float]:
        mu = [self.initial_mu] * N_WHEELS
        for i in range(N_WHEELS):
            k = bisect.bisect_right(self._times[i], time) - 1
            if k >= 0:
                mu[i] = self._values[i][k]
        return mu


class _CompositeFriction(_ValuesModel):
    """Several models combined wheel by wheel with :meth:`combine` (Min, Max).

    Args:
        models: at least one :class:`FrictionModel`.
    """

    def __init__(self, models: Sequence[FrictionModel]):
        if len(models) == 0:
            raise InputError("models", "must list at least one model. Got: []")
        for i, model in enumerate(models):
            if not isinstance(model, FrictionModel):
                raise InputError(f"models[{i}]", f"must be a FrictionModel. Got: {model!r}")
        self.models = tuple(models)
        self.uses_position = any(model.uses_position for model in self.models)

    def reset(self, seed: int | None = None) -> None:
        for model in self.models:
            model.reset(seed)

    @staticmethod
    @abstractmethod
    def combine(a: float, b: float) -> float:
        """One wheel's mu from two models' (NaN propagates, as in numpy)."""

    def values(self, time: float, contact_xy: list | None) -> list[float]:
        mu = self.models[0].values(time, contact_xy)
        combine = self.combine
        for model in self.models[1:]:
            other = model.values(time, contact_xy)
            mu = [combine(a, b) for a, b in zip(mu, other, strict=False)]
        return mu


class MinFriction(_CompositeFriction):
    """The pointwise minimum of several models (e.g. patches, then a slippery wheel).

    Args:
        models: at least one :class:`FrictionModel`.
    """

    @staticmethod
    def combine(a: float, b: float) -> float:
        # np.minimum's result, NaN included (a model of the user's may return one)
        return a if a <= b or a != a else b


class MaxFriction(_CompositeFriction):
    """The pointwise maximum of several models: ``max(random_wheel, window)``, the window
    0 where or when the signal applies and ``inf`` elsewhere, confines a seeded signal to
    a patch or a time span (in a :class:`MinFriction` with the rest of the ground).

    Args:
        models: at least one :class:`FrictionModel`.
    """

    @staticmethod
    def combine(a: float, b: float) -> float:
        # np.maximum's result, NaN included
        return a if a >= b or a != a else b


# -- configuration ------------------------------------------------------------------


def _tables(table: Table, key: str) -> list[Table]:
    """The list of tables under ``key`` (TOML ``[[terrain.patches]]``), each with its own prefix."""
    items = table.raw(key)
    if not isinstance(items, list) or not all(isinstance(item, Mapping) for item in items):
        raise table.error(key, "must be a list of tables", items)
    return [
        Table(dict(item), table.path, f"{table.key(key)}[{i}].") for i, item in enumerate(items)
    ]


_PATCH_SHAPES: dict[str, Callable[..., Patch]] = {
    "rectangle": RectanglePatch.checked,
    "circle": CirclePatch.checked,
}


def _patch_from_table(table: Table) -> Patch:
    shape = table.string("shape", choices=tuple(_PATCH_SHAPES))
    return build_from_table(table, _PATCH_SHAPES[shape], ignore=("shape",))


def _event_from_table(table: Table) -> FrictionEvent:
    return build_from_table(table, FrictionEvent.checked)


def _model_from_table(table: Table) -> FrictionModel:
    kind, nested = _MODELS[table.string("model", choices=MODEL_NAMES)]
    converted = {
        key: [build(item) for item in _tables(table, key)]
        for key, build in nested.items()
        if key in table
    }
    return build_from_table(table, kind, ignore=("model",), **converted)


# model name -> (class, {key holding a list of sub-tables: builder of one item})
_MODELS: dict[str, tuple[type[FrictionModel], dict[str, Callable[[Table], Any]]]] = {
    "uniform": (UniformFriction, {}),
    "patches": (PatchFriction, {"patches": _patch_from_table}),
    "random_wheel": (RandomWheelFriction, {}),
    "scripted": (ScriptedFriction, {"events": _event_from_table}),
    "min": (MinFriction, {"models": _model_from_table}),
    "max": (MaxFriction, {"models": _model_from_table}),
}
MODEL_NAMES = tuple(_MODELS)


def terrain_from_dict(data: Mapping | Table, prefix: str = "terrain.") -> FrictionModel:
    """Build a friction model from a parsed ``[terrain]`` table.

    ``model`` selects the kind; the other keys are the constructor's arguments::

        model = "uniform"        mu
        model = "patches"        base_mu, [[patches]] with shape = "rectangle"
                                 (x_min, x_max, y_min, y_max, mu) or "circle"
                                 (center = [x, y], radius, mu)
        model = "random_wheel"   wheel, mu_low, mu_high, correlation_time, seed = 0
        model = "scripted"       initial_mu = inf, [[events]] with time, wheel, mu
        model = "min"            [[models]], each a terrain table
        model = "max"            [[models]], each a terrain table

    Raises:
        ConfigError: naming the dotted key (e.g. ``terrain.models[1].mu_low``) and the value.
    """
    return _model_from_table(as_table(data, prefix))
