"""Heading profiles of trajectory segments: how the desired heading psi moves while a
segment runs (issue 13 item 4).

A segment without a profile (``heading`` None, the default and the only kind before)
holds the heading it starts with. A profile gives, at the segment's local time ``tau``
[s] in ``[0, duration]``, the heading offset from the segment's start heading, the yaw
rate and the yaw acceleration ``(dpsi, w, alpha)`` [rad, rad/s, rad/s^2], analytically
(``w`` is the derivative of ``dpsi``, ``alpha`` of ``w``). Kinds (``kind`` of a
segment's ``heading`` table in a config file):

* :class:`YawRate` (``rate``): a constant yaw rate, ramped from 0 with the smoothstep
  of the segment speed ramps over ``ramp`` [s]; on a ``hold`` segment it turns the
  vehicle on the spot.
* :class:`HeadingWaypoints` (``waypoints``): cubic Hermite through timed headings
  relative to the segment's start heading (slopes by finite differences, zero at the
  ends, so the yaw rate starts and ends at 0); held at the last heading after the last
  time.
* :class:`Tangent` (``tangent``): the heading follows the direction of travel plus a
  constant ``offset``, from the segment's geometry (a line's direction, a circle's
  tangent, a sine's ``atan(A k cos(k s))``), so it is defined at rest too; line, sine
  and circle segments only (a waypoints or hold segment has no direction while it is
  at rest).

The heading is continuous: each segment starts at the heading the one before ended at
(the start pose's psi for the first). A tangent profile fixes the heading absolutely,
so the trajectory checks that it starts within :data:`TANGENT_TOLERANCE` of the
heading before it (one-line error naming ``segments[i].heading``). The yaw rate may
step at a join like the velocity; the trajectory's ``blend`` removes both steps.

Limits, checked when a segment is built (in code, from a file or from the wire), in the
style of the speed and acceleration limits of :mod:`allocator.control.trajectory`: the
peak yaw rate over the segment (blends included) is at most :data:`MAX_YAW_RATE` and
the peak yaw acceleration at most :data:`MAX_YAW_ACCELERATION`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np

from allocator.errors import InputError
from allocator.validation import as_number

#: [rad/s] (172 deg/s) the casters' steering axes then move at h w = 0.65 m/s, which on
#: top of the 2 m/s speed limit stays below the wheels' no-load 2.75 m/s
MAX_YAW_RATE = 3.0
#: [rad/s^2] with the vehicle's yaw inertia (about 10 kg m^2) a quarter of what the
#: motors give in yaw (about 30 rad/s^2; friction mu 0.8: 37), so that together with
#: the 4 m/s^2 translation limit (63 % of the motors) the sum stays within them
MAX_YAW_ACCELERATION = 8.0
#: [rad] how far a tangent heading may start from the heading before it (1 mrad)
TANGENT_TOLERANCE = 1e-3
MAX_HEADING_POINTS = 10_000  # per heading waypoints profile
MAX_HEADING = 1e4  # [rad] largest heading offset of a waypoint
_SLACK = 1e-9  # relative round-off allowed at a limit


class Timed(Protocol):
    """What a profile needs of its segment: its duration [s]."""

    @property
    def duration(self) -> float: ...


class Directed(Timed, Protocol):
    """A segment with a direction of travel at every instant (line, sine, circle)."""

    def travel_direction(self, tau: float) -> tuple[float, float, float]:
        """Direction of travel [rad] in W, its rate [rad/s] and acceleration [rad/s^2]."""
        ...

    def travel_direction_peaks(self) -> tuple[float, float]:
        """Peak |rate| [rad/s] and a bound of the peak |acceleration| [rad/s^2]."""
        ...


def smoothstep_ramp(tau: float, value: float, ramp: float) -> tuple[float, float, float]:
    """A quantity ramped in with the smoothstep ``value (3 u^2 - 2 u^3)``, ``u = tau /
    ramp``, then held: its integral, value and derivative at local time ``tau`` [s]
    (a segment's distance, speed [m/s] and acceleration; a yaw rate's angle, rate and
    acceleration). ``ramp`` = 0: the value from ``tau`` = 0."""
    if ramp > 0.0 and tau < ramp:
        u = tau / ramp
        return (
            value * ramp * (u**3 - 0.5 * u**4),
            value * (3 * u**2 - 2 * u**3),
            value / ramp * (6 * u - 6 * u**2),
        )
    if ramp > 0.0:
        return value * (0.5 * ramp + (tau - ramp)), value, 0.0
    return value * tau, value, 0.0


@dataclass(frozen=True)
class YawRate:
    """A constant yaw ``rate`` [rad/s] (counter-clockwise positive), ramped in over
    ``ramp`` [s] (at most the segment's duration; 0: from the segment's start)."""

    rate: float
    ramp: float = 0.0

    def __post_init__(self) -> None:
        as_number("heading.rate", self.rate)
        as_number("heading.ramp", self.ramp, low=0.0)
        check_yaw_peaks("heading.rate", abs(self.rate), 0.0, "the rate itself")

    def check(self, segment: Timed) -> None:
        if not self.ramp <= segment.duration:
            raise InputError(
                "heading.ramp",
                f"must be at most the segment's duration ({segment.duration:g} s). "
                f"Got: {self.ramp:g}",
            )

    def peaks(self, segment: Timed) -> tuple[float, float]:
        """Peak yaw rate [rad/s] and yaw acceleration [rad/s^2]: ``|rate|``, ``1.5 |rate| /
        ramp``."""
        return abs(self.rate), (1.5 * abs(self.rate) / self.ramp if self.ramp > 0.0 else 0.0)

    def evaluate(self, tau: float, segment: Timed) -> tuple[float, float, float]:
        return smoothstep_ramp(tau, self.rate, self.ramp)


@dataclass(frozen=True)
class HeadingWaypoints:
    """Cubic Hermite through timed ``headings`` [rad] (relative to the first), ``times``
    [s] from 0, increasing, the last at most the segment's duration; 2 to
    :data:`MAX_HEADING_POINTS` of them. The curve is built once, when it is checked."""

    times: tuple  # (n,) [s]
    headings: tuple  # (n,) [rad], relative to headings[0]
    #: the curve as lists: times, headings relative to the first, slopes [rad/s]
    _lists: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if hasattr(self.times, "__len__") and len(self.times) > MAX_HEADING_POINTS:
            raise InputError(
                "heading.points",
                f"must be 2 to {MAX_HEADING_POINTS} points. Got: {len(self.times)} times",
            )
        try:
            t = np.asarray(self.times, dtype=float)
            h = np.asarray(self.headings, dtype=float)
        except (TypeError, ValueError):
            raise InputError("heading.points", "times and headings must be numbers") from None
        if t.ndim != 1 or not 2 <= len(t) <= MAX_HEADING_POINTS or h.shape != t.shape:
            raise InputError(
                "heading.points",
                f"must be 2 to {MAX_HEADING_POINTS} points, as many headings as times. "
                f"Got: times {t.shape}, headings {h.shape}",
            )
        if (
            not np.isfinite(t).all()
            or not np.isfinite(h).all()
            or t[0] != 0.0
            or np.any(np.diff(t) <= 0)
            or np.abs(h).max() > MAX_HEADING
        ):
            raise InputError(
                "heading.points",
                f"times must start at 0 and increase; headings finite, within {MAX_HEADING:g} rad",
            )
        h = h - h[0]
        slopes = np.zeros_like(h)
        slopes[1:-1] = (h[2:] - h[:-2]) / (t[2:] - t[:-2])
        object.__setattr__(self, "_lists", (t.tolist(), h.tolist(), slopes.tolist()))

    def check(self, segment: Timed) -> None:
        if not self._lists[0][-1] <= segment.duration * (1.0 + _SLACK):
            raise InputError(
                "heading.points",
                f"the last time ({self._lists[0][-1]:g} s) must be at most the segment's "
                f"duration ({segment.duration:g} s)",
            )

    def peaks(self, segment: Timed) -> tuple[float, float]:
        """Peak yaw rate [rad/s] and yaw acceleration [rad/s^2], exact: on each interval the
        rate is quadratic in u (peak at an end or at its vertex), the acceleration
        linear (peak at an end)."""
        t, h, s = (np.asarray(x) for x in self._lists)
        dt = np.diff(t)
        p0, p1, m0, m1 = h[:-1], h[1:], s[:-1] * dt, s[1:] * dt
        # rate * dt = a u^2 + b u + c
        a = 6 * p0 + 3 * m0 - 6 * p1 + 3 * m1
        b = -6 * p0 - 4 * m0 + 6 * p1 - 2 * m1
        c = m0
        with np.errstate(all="ignore"):  # tiny intervals: inf (or nan), refused as inf
            vertex = np.where(a != 0.0, np.clip(-b / (2 * a), 0.0, 1.0), 0.0)
            rate = max(
                float(np.abs((a * u**2 + b * u + c) / dt).max())
                for u in (np.zeros_like(dt), np.ones_like(dt), vertex)
            )
            start, end = b / dt**2, (2 * a + b) / dt**2
            acceleration = float(max(np.abs(start).max(), np.abs(end).max()))
        return _inf_unless_finite(rate), _inf_unless_finite(acceleration)

    def evaluate(self, tau: float, segment: Timed) -> tuple[float, float, float]:
        times, headings, slopes = self._lists
        if tau >= times[-1]:
            return headings[-1], 0.0, 0.0
        i = min(max(bisect.bisect_right(times, tau) - 1, 0), len(times) - 2)
        dt = times[i + 1] - times[i]
        u = (tau - times[i]) / dt
        p0, p1, m0, m1 = headings[i], headings[i + 1], slopes[i] * dt, slopes[i + 1] * dt
        return (
            (2 * u**3 - 3 * u**2 + 1) * p0
            + (u**3 - 2 * u**2 + u) * m0
            + (-2 * u**3 + 3 * u**2) * p1
            + (u**3 - u**2) * m1,
            (
                (6 * u**2 - 6 * u) * p0
                + (3 * u**2 - 4 * u + 1) * m0
                + (-6 * u**2 + 6 * u) * p1
                + (3 * u**2 - 2 * u) * m1
            )
            / dt,
            ((12 * u - 6) * p0 + (6 * u - 4) * m0 + (-12 * u + 6) * p1 + (6 * u - 2) * m1) / dt**2,
        )


def _inf_unless_finite(value: float) -> float:
    return value if math.isfinite(value) else math.inf


@dataclass(frozen=True)
class Tangent:
    """The heading follows the direction of travel plus ``offset`` [rad] (0: the
    vehicle's x axis points along the path)."""

    offset: float = 0.0

    def __post_init__(self) -> None:
        as_number("heading.offset", self.offset, low=-MAX_HEADING, high=MAX_HEADING)

    def check(self, segment: Timed) -> None:
        if not hasattr(segment, "travel_direction"):
            raise InputError(
                "heading",
                f"a tangent heading needs a line, sine or circle segment (a "
                f"{type(segment).__name__.lower()} segment has no direction at rest); "
                "use a rate or waypoints heading",
            )

    def start_heading(self, segment: Directed) -> float:
        """The heading [rad] in W this profile starts with (direction of travel + offset)."""
        return segment.travel_direction(0.0)[0] + self.offset

    def peaks(self, segment: Directed) -> tuple[float, float]:
        return segment.travel_direction_peaks()

    def evaluate(self, tau: float, segment: Directed) -> tuple[float, float, float]:
        theta, rate, acceleration = segment.travel_direction(tau)
        return theta - segment.travel_direction(0.0)[0], rate, acceleration


HEADING_TYPES = (YawRate, HeadingWaypoints, Tangent)
#: a segment's heading profile, one of :data:`HEADING_TYPES`
Heading = YawRate | HeadingWaypoints | Tangent


def check_heading(segment: Any, heading: object) -> None:
    """``heading`` (None, or one of :data:`HEADING_TYPES`) fits ``segment`` and keeps its
    peak yaw rate and yaw acceleration within the limits.

    Raises:
        InputError: naming ``heading`` or its field (``heading.ramp``, ``heading.points``)."""
    if heading is None:
        return
    if type(heading) not in HEADING_TYPES:
        raise InputError(
            "heading",
            f"must be None, a YawRate, HeadingWaypoints or Tangent. Got: {type(heading).__name__}",
        )
    profile = cast(Heading, heading)
    profile.check(segment)
    rate, acceleration = profile.peaks(segment)
    check_yaw_peaks("heading", rate, acceleration, f"the {kind_of(profile)} heading")


def check_yaw_peaks(name: str, rate: float, acceleration: float, detail: str) -> None:
    """Peak yaw rate [rad/s] and yaw acceleration [rad/s^2] within the limits."""
    for what, value, limit, unit in (
        ("yaw rate", rate, MAX_YAW_RATE, "rad/s"),
        ("yaw acceleration", acceleration, MAX_YAW_ACCELERATION, "rad/s^2"),
    ):
        if not value <= limit * (1.0 + _SLACK):
            raise InputError(
                name,
                f"implies a peak {what} of {value:.3g} {unit} = {math.degrees(value):.3g} "
                f"deg{unit[3:]} ({detail}), above the limit {limit} {unit} = "
                f"{math.degrees(limit):.3g} deg{unit[3:]}",
            )


def kind_of(heading: Heading) -> str:
    """The profile's ``kind`` in a config file: ``rate``, ``waypoints`` or ``tangent``."""
    return {YawRate: "rate", HeadingWaypoints: "waypoints", Tangent: "tangent"}[type(heading)]


def wrap(angle: float) -> float:
    """``angle`` [rad] wrapped to (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped
