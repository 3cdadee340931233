"""Desired trajectories: timed segments chained end to end, with a heading profile each.

Every segment gives, at local time ``tau`` in ``[0, duration]``, the position offset
from its own start, the velocity and the acceleration in the world frame W
(analytically; no numerical differentiation) as six floats
``(x, y, vx, vy, ax, ay)`` [m, m/s, m/s^2]. A :class:`Trajectory` chains them
from a start pose: each segment starts where the previous one ended, in position and
in heading. Each segment takes an optional ``heading`` profile
(:mod:`allocator.control.heading`: a constant yaw rate, heading waypoints, or the
heading tangent to the path); without one the heading is held, as in the paper's
scenario.

Segment kinds (``kind`` key in a config file):

* ``line``: constant velocity along ``direction_deg``.
* ``sine``: progress at ``speed`` [m/s] along ``direction_deg`` with a lateral
  offset ``amplitude sin(2 pi s / wavelength)`` (s the progress). ``speed`` is the
  progress speed along the path's axis.
* ``circle``: constant ``speed`` on a circle of ``radius``, turning ``left`` or
  ``right`` of the initial direction ``direction_deg``.
* ``waypoints``: cubic Hermite through timed points ``[[t, x, y], ...]`` relative
  to the segment start (t from 0), velocities by finite differences (zero at the
  ends).
* ``hold``: stand still.

``line``, ``sine`` and ``circle`` take ``ramp`` [s]: the speed rises from 0 with a
smoothstep over the first ``ramp`` seconds, so a vehicle at rest is not asked for
a velocity step.

Limits: a trajectory beyond the vehicle's limits is rejected, never clipped and never
followed blindly. Every segment checks itself when it is built (in code, from a
config file or from a wire message): its parameters are finite and in range, and its
peak speed and peak acceleration over the whole segment (computed from the
analytic profile; for ``sine`` a tight upper bound) are at most :data:`MAX_SPEED`
= 2 m/s and :data:`MAX_ACCELERATION` = 4 m/s^2, and its heading profile's peak yaw
rate and yaw acceleration at most :data:`~allocator.control.heading.MAX_YAW_RATE` =
3 rad/s and :data:`~allocator.control.heading.MAX_YAW_ACCELERATION` = 8 rad/s^2.
A segment without a ramp starts
at its full speed (a velocity step of at most ``MAX_SPEED``, e.g. between the
paper's two sines, whose reference is itself piecewise: "a sine curve ... at 0.2 m/s
for 50 seconds firstly, and then ... another sine curve with the speed of 0.15 m/s",
section V), which the PD law absorbs.

Joins and the end (options of :class:`Trajectory`, keys of ``[trajectory]``):
:meth:`Trajectory.velocity_steps` reports the velocity step at each join,
:meth:`Trajectory.yaw_rate_steps` the yaw rate step. ``blend = T``
[s] removes them: segment k's reference gets the correction ``-dv g(tau)``, dv its
step, ``g' = 1 - smoothstep(tau / T)``, so its velocity starts at the previous
segment's end velocity and reaches its own after T s (the correction's offset
``-dv T / 2`` carries over to the later segments); the added speed is at most
``|dv|`` and the added acceleration ``1.5 |dv| / T``, both checked against the limits
with the segment's peaks; the yaw rate step ``dw`` the same way (heading offset ``-dw
T / 2``, added yaw rate ``|dw|`` and yaw acceleration ``1.5 |dw| / T``, checked).
The heading itself never steps: a tangent heading must start at the heading before
it (checked). ``stop_ramp = S`` [s] appends a stop: from the end velocity v and yaw
rate w to rest over S s with the same smoothstep (peak decelerations ``1.5 |v| / S``
and ``1.5 |w| / S``, checked), instead of the reference stopping dead at the end.
Both default to 0 (steps and a dead stop, as before); ``pcv drive`` does not carry
them over the wire. Errors are :class:`~allocator.errors.InputError` naming the field
(``ConfigError`` naming the dotted key from a file).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from allocator.config import Table
from allocator.control.heading import (
    MAX_HEADING_POINTS,
    MAX_YAW_ACCELERATION,
    TANGENT_TOLERANCE,
    Heading,
    HeadingWaypoints,
    Tangent,
    YawRate,
    check_heading,
    check_yaw_peaks,
    smoothstep_ramp,
    wrap,
)
from allocator.control.reference import Reference
from allocator.errors import InputError, shown
from allocator.validation import as_number, as_vector

MAX_SPEED = 2.0  # [m/s] the vehicle's limit: faster trajectories are rejected
MAX_ACCELERATION = 4.0  # [m/s^2] below what friction (mu g = 7.8) and the motors (6.3) allow
MAX_DURATION = 1e6  # [s] per segment
MIN_LENGTH = 0.01  # [m] smallest radius or wavelength
MAX_EXTENT = 1e4  # [m] largest amplitude, radius or wavelength
MAX_SEGMENTS = 10_000  # per trajectory (appends included)
MAX_WAYPOINTS = 10_000  # per waypoints segment
_SLACK = 1e-9  # relative round-off allowed at a limit


def _ramp_acceleration(speed: float, ramp: float) -> float:
    """Peak acceleration [m/s^2] of the smoothstep ramp (at u = 1/2): 1.5 speed / ramp."""
    return 1.5 * speed / ramp if ramp > 0.0 else 0.0


def _check_profile(segment: Line | Sine | Circle | Hold, duration: bool = True) -> None:
    """The common fields of a timed segment: finite, ``0 < duration <= MAX_DURATION``,
    ``0 <= speed <= MAX_SPEED``, ``0 <= ramp <= duration``, direction finite."""
    if duration:
        as_number("duration", segment.duration, low=0.0, strict_low=True, high=MAX_DURATION)
    if not isinstance(segment, Hold):  # Line, Sine, Circle: a speed profile
        as_number("speed", segment.speed, low=0.0, high=MAX_SPEED)
        as_number("direction", segment.direction)
        as_number("ramp", segment.ramp, low=0.0, high=float(segment.duration))


def _check_peak(name: str, what: str, value: float, limit: float, unit: str, detail: str) -> None:
    if not value <= limit * (1.0 + _SLACK):
        raise InputError(
            name,
            f"implies a peak {what} of {value:.3g} {unit} ({detail}), "
            f"above the limit {limit} {unit}",
        )


def _check_acceleration(ramp_part: float, other: float, name: str, detail: str) -> None:
    """Peak acceleration sqrt(ramp_part^2 + other^2); blame the ramp if it alone exceeds."""
    if ramp_part > MAX_ACCELERATION * (1.0 + _SLACK):
        _check_peak(
            "ramp", "acceleration", ramp_part, MAX_ACCELERATION, "m/s^2", "1.5 speed / ramp"
        )
    _check_peak(
        name, "acceleration", math.hypot(ramp_part, other), MAX_ACCELERATION, "m/s^2", detail
    )


@dataclass(frozen=True)
class Line:
    """Constant speed [m/s] along ``direction`` [rad] for ``duration`` [s], ramped over
    ``ramp`` [s]."""

    duration: float
    speed: float
    direction: float = 0.0  # [rad] in W
    ramp: float = 0.0
    heading: Heading | None = None  # None: the heading is held (allocator.control.heading)

    def __post_init__(self) -> None:
        _check_profile(self)
        _check_acceleration(_ramp_acceleration(self.speed, self.ramp), 0.0, "ramp", "")
        check_heading(self, self.heading)

    def travel_direction(self, tau: float) -> tuple[float, float, float]:
        """Direction of travel [rad] in W, its rate and acceleration: constant."""
        return self.direction, 0.0, 0.0

    def travel_direction_peaks(self) -> tuple[float, float]:
        return 0.0, 0.0

    def peaks(self) -> tuple[float, float]:
        """Peak speed [m/s] and peak acceleration [m/s^2] over the segment."""
        return self.speed, _ramp_acceleration(self.speed, self.ramp)

    def evaluate(self, tau: float) -> tuple:
        s, v, a = smoothstep_ramp(tau, self.speed, self.ramp)
        c, d = math.cos(self.direction), math.sin(self.direction)
        return s * c, s * d, v * c, v * d, a * c, a * d


@dataclass(frozen=True)
class Sine:
    """Progress ``speed`` [m/s] along ``direction`` [rad], lateral offset
    ``amplitude sin(2 pi s / wavelength)`` [m]."""

    duration: float
    speed: float
    amplitude: float
    wavelength: float
    direction: float = 0.0
    ramp: float = 0.0
    heading: Heading | None = None

    def __post_init__(self) -> None:
        _check_profile(self)
        as_number("amplitude", self.amplitude, low=0.0, high=MAX_EXTENT)
        as_number("wavelength", self.wavelength, low=MIN_LENGTH, high=MAX_EXTENT)
        speed, _ = self.peaks()
        _check_peak(
            "amplitude",
            "speed",
            speed,
            MAX_SPEED,
            "m/s",
            "speed sqrt(1 + (2 pi amplitude / wavelength)^2)",
        )
        ramp, slope, k = _ramp_acceleration(self.speed, self.ramp), self._slope(), self._k()
        # |accel|^2 = a^2 + g^2 (cos a - k sin v^2)^2 <= a^2 + g^2 (a^2 + k^2 v^4), g = A k
        _check_acceleration(
            ramp * math.sqrt(1.0 + slope * slope),
            slope * k * self.speed**2,
            "amplitude",
            "lateral: amplitude (2 pi / wavelength)^2 speed^2",
        )
        check_heading(self, self.heading)

    def travel_direction(self, tau: float) -> tuple[float, float, float]:
        """Direction of travel [rad] in W, its rate [rad/s] and acceleration [rad/s^2]:
        ``theta = direction + atan(g cos(k s))`` (g = amplitude k), with ``theta' =
        -g k sin / (1 + g^2 cos^2)`` and ``theta'' = -g k^2 cos (1 + 2 g^2 - g^2 cos^2) /
        (1 + g^2 cos^2)^2`` along s, so rate ``theta' v`` and acceleration ``theta'' v^2
        + theta' a``."""
        s, v, a = smoothstep_ramp(tau, self.speed, self.ramp)
        k, g = self._k(), self._slope()
        cos, sin = math.cos(k * s), math.sin(k * s)
        q = 1.0 + g * g * cos * cos
        first = -g * k * sin / q
        second = -g * k * k * cos * (1.0 + 2.0 * g * g - g * g * cos * cos) / (q * q)
        return self.direction + math.atan(g * cos), first * v, second * v * v + first * a

    def travel_direction_peaks(self) -> tuple[float, float]:
        """Peak turn rate [rad/s] (``g k speed``, at the zero crossings) and a bound of
        the peak turn acceleration [rad/s^2] (``max|theta''| speed^2 + g k 1.5 speed /
        ramp``, exact without a ramp; ``max|theta''|`` at a root of its derivative in
        ``x = cos^2``: ``g^4 x^2 - 6 g^2 (1 + g^2) x + 1 + 2 g^2 = 0``, or at cos = 1)."""
        k, g = self._k(), self._slope()
        if g == 0.0:
            return 0.0, 0.0
        candidates = [1.0]
        b, disc = 3.0 * (1.0 + g * g), 9.0 * (1.0 + g * g) ** 2 - (1.0 + 2.0 * g * g)
        for x in ((b - math.sqrt(disc)) / (g * g), (b + math.sqrt(disc)) / (g * g)):
            if 0.0 <= x <= 1.0:
                candidates.append(math.sqrt(x))
        curvature = max(
            g * k * k * c * (1.0 + 2.0 * g * g - g * g * c * c) / (1.0 + g * g * c * c) ** 2
            for c in candidates
        )
        ramp = _ramp_acceleration(self.speed, self.ramp)
        return g * k * self.speed, curvature * self.speed**2 + g * k * ramp

    def _k(self) -> float:
        return 2.0 * math.pi / self.wavelength

    def _slope(self) -> float:
        return self.amplitude * self._k()

    def peaks(self) -> tuple[float, float]:
        """Peak speed [m/s] and an upper bound of the peak acceleration [m/s^2]
        (exact without a ramp)."""
        ramp, slope, k = _ramp_acceleration(self.speed, self.ramp), self._slope(), self._k()
        return (
            self.speed * math.sqrt(1.0 + slope * slope),
            math.sqrt(ramp * ramp * (1.0 + slope * slope) + (slope * k * self.speed**2) ** 2),
        )

    def evaluate(self, tau: float) -> tuple:
        s, v, a = smoothstep_ramp(tau, self.speed, self.ramp)
        k = 2.0 * math.pi / self.wavelength
        sin, cos = math.sin(k * s), math.cos(k * s)
        lateral = self.amplitude * sin  # offset along the normal
        lateral_rate = self.amplitude * k * cos * v
        lateral_accel = self.amplitude * k * (cos * a - k * sin * v * v)
        c, d = math.cos(self.direction), math.sin(self.direction)  # axis (c, d), normal (-d, c)
        return (
            s * c - lateral * d,
            s * d + lateral * c,
            v * c - lateral_rate * d,
            v * d + lateral_rate * c,
            a * c - lateral_accel * d,
            a * d + lateral_accel * c,
        )


class Turn(StrEnum):
    """Side a :class:`Circle` turns to, relative to its initial direction (``turn`` of a
    circle segment in a config file; ``pcv.v1.Turn`` on the wire)."""

    LEFT = "left"  #: counter-clockwise seen from above
    RIGHT = "right"  #: clockwise


@dataclass(frozen=True)
class Circle:
    """Constant ``speed`` [m/s] on a circle of ``radius`` [m], turning left or right of
    the initial ``direction`` [rad]."""

    duration: float
    speed: float
    radius: float
    direction: float = 0.0
    left: bool = True
    ramp: float = 0.0
    heading: Heading | None = None

    def __post_init__(self) -> None:
        _check_profile(self)
        as_number("radius", self.radius, low=MIN_LENGTH, high=MAX_EXTENT)
        if not isinstance(self.left, bool | np.bool_):
            raise InputError("left", f"must be true or false. Got: {shown(self.left)}")
        _check_acceleration(
            _ramp_acceleration(self.speed, self.ramp),
            self.speed**2 / self.radius,
            "radius",
            "centripetal: speed^2 / radius",
        )
        check_heading(self, self.heading)

    def travel_direction(self, tau: float) -> tuple[float, float, float]:
        """Direction of travel [rad] in W, its rate ``+-v / radius`` [rad/s] and
        acceleration ``+-a / radius`` [rad/s^2]."""
        s, v, a = smoothstep_ramp(tau, self.speed, self.ramp)
        turn = 1.0 if self.left else -1.0
        return (
            self.direction + turn * s / self.radius,
            turn * v / self.radius,
            turn * a / self.radius,
        )

    def travel_direction_peaks(self) -> tuple[float, float]:
        return self.speed / self.radius, _ramp_acceleration(self.speed, self.ramp) / self.radius

    @property
    def turn(self) -> Turn:
        """The side it turns to (``left`` as a :class:`Turn`)."""
        return Turn.LEFT if self.left else Turn.RIGHT

    def peaks(self) -> tuple[float, float]:
        """Peak speed [m/s] and an upper bound of the peak acceleration [m/s^2]."""
        return self.speed, math.hypot(
            _ramp_acceleration(self.speed, self.ramp), self.speed**2 / self.radius
        )

    def evaluate(self, tau: float) -> tuple:
        s, v, a = smoothstep_ramp(tau, self.speed, self.ramp)
        turn = 1.0 if self.left else -1.0
        radius = self.radius
        heading = self.direction + turn * s / radius  # direction of motion
        tx, ty = math.cos(heading), math.sin(heading)  # tangent
        rx, ry = turn * ty, -turn * tx  # centre -> point
        cx, cy = -turn * radius * math.sin(self.direction), turn * radius * math.cos(self.direction)
        centripetal = v * v / radius
        return (
            cx + radius * rx,
            cy + radius * ry,
            v * tx,
            v * ty,
            a * tx - centripetal * rx,
            a * ty - centripetal * ry,
        )


@dataclass(frozen=True)
class Waypoints:
    """Cubic Hermite through timed points; ``times`` [s] from 0, increasing,
    ``points`` [m] relative to the segment start; 2 to :data:`MAX_WAYPOINTS` of them.

    The curve's arrays (times, points, slopes) are built once, when the segment is
    checked: :meth:`evaluate` only looks the interval up (issue 14: rebuilding them
    on every call raised a 10 000-point trajectory's period from 0.52 to 3.18 ms).
    """

    times: tuple  # (n,) [s] from 0, increasing
    points: tuple  # (n, 2) [m] relative to the segment start
    heading: Heading | None = None  # rate or waypoints (a tangent needs a direction at rest)
    #: the curve, precomputed: times (n,), points (n, 2), slopes (n, 2) [m/s]
    _curve: tuple = field(init=False, repr=False, compare=False)
    #: the same as lists: times, x, y, x slopes, y slopes
    _lists: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if hasattr(self.times, "__len__") and len(self.times) > MAX_WAYPOINTS:
            raise InputError(  # before anything is copied
                "points",
                f"must be 2 to {MAX_WAYPOINTS} points (n, 2) with n times. "
                f"Got: {len(self.times)} times",
            )
        try:
            t = np.asarray(self.times, dtype=float)
            p = np.asarray(self.points, dtype=float)
        except (TypeError, ValueError):
            raise InputError("points", "times (n,) and points (n, 2) must be numbers") from None
        if t.ndim != 1 or not 2 <= len(t) <= MAX_WAYPOINTS or p.shape != (len(t), 2):
            raise InputError(
                "points",
                f"must be 2 to {MAX_WAYPOINTS} points (n, 2) with n times. "
                f"Got: times {t.shape}, points {p.shape}",
            )
        if (
            not np.isfinite(t).all()
            or not np.isfinite(p).all()
            or t[0] != 0.0
            or np.any(np.diff(t) <= 0)
            or t[-1] > MAX_DURATION
            or np.abs(p).max() > MAX_EXTENT
        ):
            raise InputError(
                "points",
                "times must start at 0 and increase (at most "
                f"{MAX_DURATION:g} s); values finite, within {MAX_EXTENT:g} m",
            )
        t.flags.writeable = p.flags.writeable = False
        slopes = self._slopes(t, p)
        slopes.flags.writeable = False
        object.__setattr__(self, "_curve", (t, p, slopes))
        object.__setattr__(  # the same numbers as lists, for evaluate
            self, "_lists", (t.tolist(), *p.T.tolist(), *slopes.T.tolist())
        )
        speed, acceleration = self.peaks()
        _check_peak("points", "speed", speed, MAX_SPEED, "m/s", "the Hermite curve")
        _check_peak(
            "points", "acceleration", acceleration, MAX_ACCELERATION, "m/s^2", "the Hermite curve"
        )
        check_heading(self, self.heading)

    @property
    def duration(self) -> float:
        return self.times[-1]

    def _slopes(self, t: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        slopes = np.zeros_like(p)
        slopes[1:-1] = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
        return slopes

    def peaks(self) -> tuple[float, float]:
        """Peak speed [m/s] and peak acceleration [m/s^2] of the curve, exact: on each
        interval the velocity is ``a u^2 + b u + c`` (u in [0, 1]), whose norm peaks at
        an end or at a real root in [0, 1] of the cubic ``d|v|^2/du = 0``; the
        acceleration is linear in u, so it peaks at an end."""
        t, p, slopes = self._curve
        h = np.diff(t)[:, None]  # (n-1, 1)
        p0, p1, m0, m1 = p[:-1], p[1:], slopes[:-1] * h, slopes[1:] * h
        a = (6 * p0 + 3 * m0 - 6 * p1 + 3 * m1) / h
        b = (-6 * p0 - 4 * m0 + 6 * p1 - 2 * m1) / h
        c = m0 / h
        dot = lambda x, y: (x * y).sum(axis=1)  # noqa: E731
        cubic = np.stack(
            [2 * dot(a, a), 3 * dot(a, b), dot(b, b) + 2 * dot(a, c), dot(b, c)], axis=1
        )
        u = [np.zeros(len(h)), np.ones(len(h))]
        curved = cubic[:, 0] > 1e-12 * np.abs(cubic).max(initial=0.0)
        if curved.any():  # roots as eigenvalues of the companion matrices, all intervals at once
            lead = cubic[curved]
            companion = np.zeros((len(lead), 3, 3))
            companion[:, 0, :] = -lead[:, 1:] / lead[:, :1]
            companion[:, 1, 0] = companion[:, 2, 1] = 1.0
            roots = np.linalg.eigvals(companion)  # (k, 3)
            real = np.where(np.abs(roots.imag) < 1e-9, np.clip(roots.real, 0.0, 1.0), 0.0)
            for column in real.T:
                candidate = np.zeros(len(h))
                candidate[curved] = column
                u.append(candidate)
        speed = max(
            float(np.linalg.norm(a * x[:, None] ** 2 + b * x[:, None] + c, axis=1).max()) for x in u
        )
        start = (-6 * p0 - 4 * m0 + 6 * p1 - 2 * m1) / h**2
        end = (6 * p0 + 2 * m0 - 6 * p1 + 4 * m1) / h**2
        return speed, float(
            max(np.linalg.norm(start, axis=1).max(), np.linalg.norm(end, axis=1).max())
        )

    def evaluate(self, tau: float) -> tuple:
        """Position offset, velocity and acceleration at ``tau`` [s] (the interval by
        bisection, then the Hermite basis on Python floats: the same operations as
        on the arrays, a tenth of the time)."""
        times, px, py, sx, sy = self._lists
        i = min(max(bisect.bisect_right(times, tau) - 1, 0), len(times) - 2)
        h = times[i + 1] - times[i]
        u = (tau - times[i]) / h
        h00, h10, h01, h11 = (
            2 * u**3 - 3 * u**2 + 1,
            u**3 - 2 * u**2 + u,
            -2 * u**3 + 3 * u**2,
            u**3 - u**2,
        )
        d00, d10, d01, d11 = (
            6 * u**2 - 6 * u,
            3 * u**2 - 4 * u + 1,
            -6 * u**2 + 6 * u,
            3 * u**2 - 2 * u,
        )
        s00, s10, s01, s11 = 12 * u - 6, 6 * u - 4, -12 * u + 6, 6 * u - 2
        out = []
        for p, slope in ((px, sx), (py, sy)):
            p0, p1, m0, m1 = p[i], p[i + 1], slope[i] * h, slope[i + 1] * h
            out.append(
                (
                    h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1 - p[0],
                    (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h,
                    (s00 * p0 + s10 * m0 + s01 * p1 + s11 * m1) / h**2,
                )
            )
        (x, vx, ax), (y, vy, ay) = out
        return x, y, vx, vy, ax, ay


@dataclass(frozen=True)
class Hold:
    """Stand still for ``duration`` [s] (turning on the spot with a rate or waypoints
    heading)."""

    duration: float
    heading: Heading | None = None

    def __post_init__(self) -> None:
        _check_profile(self)
        check_heading(self, self.heading)

    def peaks(self) -> tuple[float, float]:
        return 0.0, 0.0

    def evaluate(self, tau: float) -> tuple:
        return (0.0,) * 6


def _blend(tau: float, length: float) -> tuple[float, float, float]:
    """g, g' and g'' at ``tau`` of the join blend and the stop ramp: ``g' = 1 -
    smoothstep(tau / length)``, ``g(0) = 0``; constant ``length / 2`` after ``length``."""
    if tau >= length:
        return 0.5 * length, 0.0, 0.0
    u = tau / length
    return (
        tau - length * (u**3 - 0.5 * u**4),
        1.0 - (3 * u**2 - 2 * u**3),
        -(6 * u - 6 * u**2) / length,
    )


class Trajectory:
    """Segments chained from ``start_pose`` (x, y, psi) in W, in position and heading.

    Before t = 0 and after the end the reference holds still at the end points.
    """

    def __init__(
        self,
        segments: Sequence[Segment],
        start_pose: ArrayLike = (0.0, 0.0, 0.0),
        blend: float = 0.0,
        stop_ramp: float = 0.0,
    ) -> None:
        """Args: segments: 1 to :data:`MAX_SEGMENTS` segments (each checked its limits
        when built); start_pose: (3,) finite (x [m], y [m], psi [rad]); blend: [s] the
        velocity steps at the joins blended over this time (0: kept); stop_ramp: [s]
        a stop from the end velocity over this time appended (0: none) (module
        docstring).

        Raises:
            InputError: naming ``segments[i]``, ``segments[i].heading`` (a tangent
                heading that does not start at the heading before it), ``start_pose``,
                ``blend`` (longer than a segment it blends, or beyond the limits) or
                ``stop_ramp``."""
        segments = list(segments) if isinstance(segments, list | tuple) else segments
        if not isinstance(segments, list) or not 1 <= len(segments) <= MAX_SEGMENTS:
            raise InputError(
                "segments",
                f"a trajectory needs 1 to {MAX_SEGMENTS} segments. "
                f"Got: {shown(len(segments) if isinstance(segments, list) else segments)}",
            )
        for index, segment in enumerate(segments):
            if type(segment) not in SEGMENT_TYPES:
                raise InputError(
                    f"segments[{index}]",
                    "must be a Line, Sine, Circle, Waypoints or "
                    f"Hold. Got: {type(segment).__name__}",
                )
        self.segments = segments
        self.start_pose = as_vector("start_pose", start_pose, 3).copy()
        self.blend = as_number("blend", blend, low=0.0, high=MAX_DURATION)
        self.stop_ramp = as_number("stop_ramp", stop_ramp, low=0.0, high=MAX_DURATION)
        #: per segment, the velocity step (dvx, dvy) [m/s] at its start (0 for the first)
        self.steps = [(0.0, 0.0)] + [
            _velocity_step(before, after)
            for before, after in zip(self.segments, self.segments[1:], strict=False)
        ]
        #: per segment, the yaw rate step [rad/s] at its start (0 for the first)
        self.yaw_steps = [0.0] + [
            _heading_at(after, 0.0)[1] - _heading_at(before, before.duration)[1]
            for before, after in zip(self.segments, self.segments[1:], strict=False)
        ]
        if self.blend > 0.0:
            for index, segment in enumerate(self.segments):
                _check_blend(index, segment, self.steps[index], self.yaw_steps[index], self.blend)
        #: the heading [rad] in W at each segment's start (and the end), unwrapped
        self.headings = [float(self.start_pose[2])]
        nominal = self.headings[0]  # the same without the blends' offsets
        for index, segment in enumerate(self.segments):
            if isinstance(segment.heading, Tangent):
                _check_tangent_start(index, segment, segment.heading, nominal)
            change = _heading_at(segment, segment.duration)[0]
            if self.blend > 0.0:
                change -= self.yaw_steps[index] * 0.5 * self.blend  # the blend's offset
            nominal += _heading_at(segment, segment.duration)[0]
            self.headings.append(self.headings[-1] + change if change else self.headings[-1])
        self.starts = [0.0]
        self.origins = [tuple(self.start_pose[:2].tolist())]  # (x, y) where each segment starts
        for index, segment in enumerate(self.segments):
            x, y = segment.evaluate(segment.duration)[:2]
            if self.blend > 0.0:
                (dvx, dvy), shift = self.steps[index], 0.5 * self.blend  # the blend's offset
                x, y = x - dvx * shift, y - dvy * shift
            self.starts.append(self.starts[-1] + segment.duration)
            self.origins.append((self.origins[-1][0] + x, self.origins[-1][1] + y))
        last = self.segments[-1]
        self.end_velocity = tuple(last.evaluate(last.duration)[2:4])  # blends end before
        self.end_yaw_rate = _heading_at(last, last.duration)[1]  # [rad/s]
        if self.stop_ramp > 0.0:
            deceleration = 1.5 * math.hypot(*self.end_velocity) / self.stop_ramp
            _check_peak(
                "stop_ramp",
                "deceleration",
                deceleration,
                MAX_ACCELERATION,
                "m/s^2",
                "1.5 end speed / stop_ramp",
            )
            if 1.5 * abs(self.end_yaw_rate) / self.stop_ramp > MAX_YAW_ACCELERATION:
                check_yaw_peaks(
                    "stop_ramp",
                    0.0,
                    1.5 * abs(self.end_yaw_rate) / self.stop_ramp,
                    "1.5 end yaw rate / stop_ramp",
                )

    @property
    def duration(self) -> float:
        """Total duration [s] (the stop ramp included)."""
        return self.starts[-1] + self.stop_ramp

    def velocity_steps(self) -> list[float]:
        """The velocity step [m/s] at the start of each segment after the first (before
        any blend): the reference's velocity jumps by this much there without one."""
        return [math.hypot(*step) for step in self.steps[1:]]

    def yaw_rate_steps(self) -> list[float]:
        """The yaw rate step [rad/s] at the start of each segment after the first (before
        any blend), signed: the reference's yaw rate jumps by this much there without one."""
        return self.yaw_steps[1:]

    def reference(self, t: float) -> Reference:
        """Desired pose, velocity and acceleration in W at time ``t`` [s] (finite).

        Raises:
            InputError: ``t`` is not a finite number (:func:`allocator.validation.as_number`)."""
        if type(t) is not float:
            t = as_number("t", t)
        elif not math.isfinite(t):
            raise InputError("t", f"must be finite. Got: {shown(t)}")
        if t >= self.starts[-1]:
            x, y = self.origins[-1]
            psi = self.headings[-1]
            if self.stop_ramp > 0.0:  # from the end velocity to rest, then still
                (vx, vy), w = self.end_velocity, self.end_yaw_rate
                g, dg, ddg = _blend(t - self.starts[-1], self.stop_ramp)
                if w != 0.0:  # the yaw rate stops with the same ramp
                    return Reference(
                        np.array([x + vx * g, y + vy * g, psi + w * g]),
                        np.array([vx * dg, vy * dg, w * dg]),
                        np.array([vx * ddg, vy * ddg, w * ddg]),
                    )
                return Reference(
                    np.array([x + vx * g, y + vy * g, psi]),
                    np.array([vx * dg, vy * dg, 0.0]),
                    np.array([vx * ddg, vy * ddg, 0.0]),
                )
            return Reference(np.array([x, y, psi]), np.zeros(3), np.zeros(3))
        k = max(0, bisect.bisect_right(self.starts, t) - 1)
        tau = max(0.0, t - self.starts[k])
        segment = self.segments[k]
        x, y, vx, vy, ax, ay = segment.evaluate(tau)
        psi, w, alpha = self.headings[k], 0.0, 0.0
        if segment.heading is not None:
            dpsi, w, alpha = segment.heading.evaluate(tau, segment)
            psi += dpsi
        if self.blend > 0.0:  # the join's velocity step blended (then its offset)
            (dvx, dvy), (g, dg, ddg) = self.steps[k], _blend(tau, self.blend)
            x, y, vx, vy = x - dvx * g, y - dvy * g, vx - dvx * dg, vy - dvy * dg
            ax, ay = ax - dvx * ddg, ay - dvy * ddg
            dw = self.yaw_steps[k]
            if dw != 0.0:  # and its yaw rate step
                psi, w, alpha = psi - dw * g, w - dw * dg, alpha - dw * ddg
        ox, oy = self.origins[k]
        return Reference(
            np.array([ox + x, oy + y, psi]), np.array([vx, vy, w]), np.array([ax, ay, alpha])
        )


def _velocity_step(before: Segment, after: Segment) -> tuple[float, float]:
    """(dvx, dvy) [m/s]: ``after``'s start velocity minus ``before``'s end velocity."""
    end, start = before.evaluate(before.duration), after.evaluate(0.0)
    return start[2] - end[2], start[3] - end[3]


def _heading_at(segment: Segment, tau: float) -> tuple[float, float, float]:
    """Heading offset [rad], yaw rate [rad/s] and yaw acceleration [rad/s^2] of
    ``segment`` at ``tau`` (zeros without a heading profile)."""
    if segment.heading is None:
        return 0.0, 0.0, 0.0
    return segment.heading.evaluate(tau, segment)  # type: ignore[arg-type]


def tangent_anchor(segments: Sequence[Segment]) -> float:
    """The start heading [rad] at which the first tangent heading of ``segments`` starts
    on its path (0 without one): the chain's own consistency can be checked from there
    before its real start heading is known (segments appended over the wire)."""
    change = 0.0
    for segment in segments:
        if isinstance(segment.heading, Tangent):
            return segment.heading.start_heading(segment) - change  # type: ignore[arg-type]
        change += _heading_at(segment, segment.duration)[0]
    return 0.0


def _check_tangent_start(index: int, segment: Segment, tangent: Tangent, heading: float) -> None:
    """``segment``'s ``tangent`` heading starts within :data:`TANGENT_TOLERANCE` of
    ``heading`` [rad]."""
    start = tangent.start_heading(segment)  # type: ignore[arg-type]
    if abs(wrap(start - heading)) > TANGENT_TOLERANCE:
        before = "the start pose's psi" if index == 0 else f"segments[{index - 1}]'s end"
        raise InputError(
            f"segments[{index}].heading",
            f"a tangent heading starts at {math.degrees(wrap(start)):.6g} deg, but the "
            f"heading there ({before}) is {math.degrees(wrap(heading)):.6g} deg; make them "
            f"agree within {TANGENT_TOLERANCE:g} rad (the offset, or the heading before)",
        )


def _check_blend(
    index: int, segment: Segment, step: tuple[float, float], yaw_step: float, blend: float
) -> None:
    """Segment ``index`` blended from its velocity ``step`` and ``yaw_step`` over ``blend``
    [s] stays within the segment and the limits (its peaks plus the blend's, a bound)."""
    size = math.hypot(*step)
    if size == 0.0 and yaw_step == 0.0:
        return
    if blend > segment.duration:
        raise InputError(
            "blend",
            f"{blend:g} s is longer than segments[{index}] ({segment.duration:g} s), "
            f"whose {'velocity' if size else 'yaw rate'} step it blends",
        )
    detail = f"segments[{index}]'s peak plus its join's blend"
    if yaw_step != 0.0:
        rate, acceleration = (
            (0.0, 0.0) if segment.heading is None else segment.heading.peaks(segment)  # type: ignore[arg-type]
        )
        check_yaw_peaks(
            "blend", rate + abs(yaw_step), acceleration + 1.5 * abs(yaw_step) / blend, detail
        )
    if size == 0.0:
        return
    speed, acceleration = segment.peaks()
    _check_peak("blend", "speed", speed + size, MAX_SPEED, "m/s", detail)
    _check_peak(
        "blend",
        "acceleration",
        acceleration + 1.5 * size / blend,
        MAX_ACCELERATION,
        "m/s^2",
        detail,
    )


def trajectory_from_table(table: Table) -> Trajectory:
    """Build a :class:`Trajectory` from a ``[trajectory]`` config table.

    Keys: ``start_pose = [x, y, psi_deg]`` (default 0s), ``blend`` and ``stop_ramp``
    [s] (default 0) and ``[[trajectory.segments]]`` tables with ``kind`` and the kind's
    keys (module docstring).
    """
    table.reject_unknown({"start_pose", "segments", "blend", "stop_ramp"})
    start = table.numbers("start_pose", 3, [0.0, 0.0, 0.0])
    segments = segments_from_table(table)
    blend = table.number("blend", 0.0, low=0.0, high=MAX_DURATION)
    stop_ramp = table.number("stop_ramp", 0.0, low=0.0, high=MAX_DURATION)
    try:
        return Trajectory(segments, (start[0], start[1], math.radians(start[2])), blend, stop_ramp)
    except InputError as exc:
        heading = exc.argument.startswith("segments[") and exc.argument.endswith("].heading")
        if exc.argument not in ("blend", "stop_ramp") and not heading:
            raise
        message = str(exc).removeprefix(f"{exc.argument}: ")
        raise table.error(exc.argument, message, table.data.get(exc.argument)) from None


def segments_from_table(table: Table) -> list[Segment]:
    """The segments of a ``[trajectory]`` table's ``segments`` list, each checked on its
    own (its limits), not yet chained."""
    raw = table.raw("segments")
    if not isinstance(raw, list) or not raw:
        raise table.error("segments", "must be a non-empty list of tables", raw)
    segments = []
    for index, data in enumerate(raw):
        if not isinstance(data, dict):
            raise table.error(f"segments[{index}]", "must be a table", data)
        segments.append(_segment(Table(data, table.path, f"{table.key('segments')}[{index}].")))
    return segments


_KEYS = {
    "line": {"kind", "duration", "speed", "direction_deg", "ramp", "heading"},
    "sine": {
        "kind",
        "duration",
        "speed",
        "amplitude",
        "wavelength",
        "direction_deg",
        "ramp",
        "heading",
    },
    "circle": {"kind", "duration", "speed", "radius", "direction_deg", "turn", "ramp", "heading"},
    "waypoints": {"kind", "points", "heading"},
    "hold": {"kind", "duration", "heading"},
}
#: heading profile kind -> its keys (``[trajectory.segments.heading]``)
_HEADING_KEYS = {
    "rate": {"kind", "rate_deg", "ramp"},
    "waypoints": {"kind", "points"},
    "tangent": {"kind", "offset_deg"},
}
#: a segment's or heading's argument -> its key in a config file
_TABLE_KEYS = {
    "direction": "direction_deg",
    "left": "turn",
    "heading.rate": "heading.rate_deg",
    "heading.offset": "heading.offset_deg",
}


SEGMENT_TYPES = (Line, Sine, Circle, Waypoints, Hold)
#: a trajectory segment, one of :data:`SEGMENT_TYPES`
Segment = Line | Sine | Circle | Waypoints | Hold


def _segment(t: Table) -> Segment:
    """A segment from its table; the segment's own checks (limits) name the key."""
    try:
        return _segment_of_table(t)
    except InputError as exc:
        key = _TABLE_KEYS.get(exc.argument, exc.argument)
        value: Any = t.data
        for part in key.split("."):  # the value at the dotted key, if any
            value = value.get(part) if isinstance(value, dict) else None
        raise t.error(key, str(exc).removeprefix(f"{exc.argument}: "), value) from None


def _heading_of_table(t: Table) -> Heading | None:
    """A segment's ``heading`` table as a profile (None if absent); angles in degrees
    (``rate_deg`` [deg/s], ``offset_deg``, ``points = [[t, heading_deg], ...]``)."""
    if "heading" not in t:
        return None
    h = t.table("heading")
    kind = h.string("kind", choices=tuple(_HEADING_KEYS))
    h.reject_unknown(_HEADING_KEYS[kind])
    if kind == "rate":
        return YawRate(
            math.radians(h.number("rate_deg")), h.number("ramp", 0.0, low=0.0, high=MAX_DURATION)
        )
    if kind == "tangent":
        return Tangent(math.radians(h.number("offset_deg", 0.0)))
    points = h.raw("points")
    if (
        not isinstance(points, list)
        or not 2 <= len(points) <= MAX_HEADING_POINTS
        or not all(isinstance(p, list) and len(p) == 2 for p in points)
    ):
        raise h.error(
            "points",
            f"must be a list of 2 to {MAX_HEADING_POINTS} [t, heading_deg] entries",
            points if not isinstance(points, list) or len(points) < 20 else None,
        )
    try:
        array = np.array(points, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise h.error("points", "must be a list of [t, heading_deg] numbers", points) from None
    return HeadingWaypoints(tuple(array[:, 0].tolist()), tuple(np.radians(array[:, 1]).tolist()))


def _segment_of_table(t: Table) -> Segment:
    kind = t.string("kind", choices=tuple(_KEYS))
    t.reject_unknown(_KEYS[kind])
    heading = _heading_of_table(t)
    if kind == "waypoints":
        points = t.raw("points")
        if (
            not isinstance(points, list)
            or len(points) < 2
            or not all(isinstance(p, list) and len(p) == 3 for p in points)
        ):
            raise t.error("points", "must be a list of at least two [t, x, y] entries", points)
        if len(points) > MAX_WAYPOINTS:
            raise t.error("points", f"at most {MAX_WAYPOINTS} points. Got: {len(points)}")
        try:
            array = np.array(points, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise t.error("points", "must be a list of [t, x, y] numbers", points) from None
        if (
            not np.all(np.isfinite(array))
            or array[0, 0] != 0.0
            or np.any(np.diff(array[:, 0]) <= 0)
        ):
            raise t.error("points", "times must start at 0 and increase; values finite", points)
        return Waypoints(
            tuple(array[:, 0]), tuple(map(tuple, array[:, 1:] - array[0, 1:])), heading
        )
    duration = t.number("duration", low=0.0, strict_low=True, high=MAX_DURATION)
    if kind == "hold":
        return Hold(duration, heading)
    speed = t.number("speed", low=0.0, high=MAX_SPEED)
    direction = math.radians(t.number("direction_deg", 0.0))
    ramp = t.number("ramp", 0.0, low=0.0, high=duration)
    if kind == "line":
        return Line(duration, speed, direction, ramp, heading)
    if kind == "sine":
        return Sine(
            duration,
            speed,
            t.number("amplitude", low=0.0, high=MAX_EXTENT),
            t.number("wavelength", low=MIN_LENGTH, high=MAX_EXTENT),
            direction,
            ramp,
            heading,
        )
    left = t.string("turn", Turn.LEFT, choices=tuple(Turn)) == Turn.LEFT
    radius = t.number("radius", low=MIN_LENGTH, high=MAX_EXTENT)
    return Circle(duration, speed, radius, direction, left, ramp, heading)
