"""Desired trajectories: timed segments chained end to end, heading held constant.

Every segment gives, at local time ``tau`` in ``[0, duration]``, the position offset
from its own start, the velocity and the acceleration in the world frame W
(analytically; no numerical differentiation) as six floats
``(x, y, vx, vy, ax, ay)`` [m, m/s, m/s^2]. A :class:`Trajectory` chains them
from a start pose: each segment starts where the previous one ended. The heading
stays at the start pose's heading throughout, as in the paper's scenario.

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
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from .config import Table
from .control import Reference
from .errors import InputError


def _progress(tau: float, speed: float, ramp: float) -> tuple[float, float, float]:
    """Distance, speed and acceleration along a path at local time ``tau`` with a
    smoothstep speed ramp ``speed (3 u^2 - 2 u^3)``, ``u = tau / ramp``."""
    if ramp > 0.0 and tau < ramp:
        u = tau / ramp
        return (speed * ramp * (u**3 - 0.5 * u**4), speed * (3 * u**2 - 2 * u**3),
                speed / ramp * (6 * u - 6 * u**2))
    if ramp > 0.0:
        return speed * (0.5 * ramp + (tau - ramp)), speed, 0.0
    return speed * tau, speed, 0.0


@dataclass(frozen=True)
class Line:
    duration: float
    speed: float
    direction: float = 0.0  # [rad] in W
    ramp: float = 0.0

    def evaluate(self, tau: float) -> tuple:
        s, v, a = _progress(tau, self.speed, self.ramp)
        c, d = math.cos(self.direction), math.sin(self.direction)
        return s * c, s * d, v * c, v * d, a * c, a * d


@dataclass(frozen=True)
class Sine:
    duration: float
    speed: float
    amplitude: float
    wavelength: float
    direction: float = 0.0
    ramp: float = 0.0

    def evaluate(self, tau: float) -> tuple:
        s, v, a = _progress(tau, self.speed, self.ramp)
        k = 2.0 * math.pi / self.wavelength
        sin, cos = math.sin(k * s), math.cos(k * s)
        lateral = self.amplitude * sin                       # offset along the normal
        lateral_rate = self.amplitude * k * cos * v
        lateral_accel = self.amplitude * k * (cos * a - k * sin * v * v)
        c, d = math.cos(self.direction), math.sin(self.direction)  # axis (c, d), normal (-d, c)
        return (s * c - lateral * d, s * d + lateral * c, v * c - lateral_rate * d,
                v * d + lateral_rate * c, a * c - lateral_accel * d, a * d + lateral_accel * c)


@dataclass(frozen=True)
class Circle:
    duration: float
    speed: float
    radius: float
    direction: float = 0.0
    left: bool = True
    ramp: float = 0.0

    def evaluate(self, tau: float) -> tuple:
        s, v, a = _progress(tau, self.speed, self.ramp)
        turn = 1.0 if self.left else -1.0
        radius = self.radius
        heading = self.direction + turn * s / radius              # direction of motion
        tx, ty = math.cos(heading), math.sin(heading)             # tangent
        rx, ry = turn * ty, -turn * tx                            # centre -> point
        cx, cy = -turn * radius * math.sin(self.direction), turn * radius * math.cos(self.direction)
        centripetal = v * v / radius
        return (cx + radius * rx, cy + radius * ry, v * tx, v * ty,
                a * tx - centripetal * rx, a * ty - centripetal * ry)


@dataclass(frozen=True)
class Waypoints:
    times: tuple      # (n,) [s] from 0, increasing
    points: tuple     # (n, 2) [m] relative to the segment start

    @property
    def duration(self) -> float:
        return self.times[-1]

    def evaluate(self, tau: float) -> tuple:
        t, p = np.asarray(self.times), np.asarray(self.points)
        slopes = np.zeros_like(p)
        slopes[1:-1] = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
        i = int(np.clip(np.searchsorted(t, tau, side="right") - 1, 0, len(t) - 2))
        h = t[i + 1] - t[i]
        u = (tau - t[i]) / h
        p0, p1, m0, m1 = p[i], p[i + 1], slopes[i] * h, slopes[i + 1] * h
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
        s00, s10, s01, s11 = 12 * u - 6, 6 * u - 4, -12 * u + 6, 6 * u - 2
        position = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
        velocity = (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h
        accel = (s00 * p0 + s10 * m0 + s01 * p1 + s11 * m1) / h**2
        position = position - p[0]
        return (*position.tolist(), *velocity.tolist(), *accel.tolist())


@dataclass(frozen=True)
class Hold:
    duration: float

    def evaluate(self, tau: float) -> tuple:
        return (0.0,) * 6


class Trajectory:
    """Segments chained from ``start_pose`` (x, y, psi) in W; heading constant.

    Before t = 0 and after the end the reference holds still at the end points.
    """

    def __init__(self, segments: list, start_pose=(0.0, 0.0, 0.0)):
        if not segments:
            raise InputError("segments", "a trajectory needs at least one segment")
        self.segments = list(segments)
        self.start_pose = np.asarray(start_pose, dtype=float)
        self.starts = [0.0]
        self.origins = [tuple(self.start_pose[:2].tolist())]  # (x, y) where each segment starts
        for segment in self.segments:
            x, y = segment.evaluate(segment.duration)[:2]
            self.starts.append(self.starts[-1] + segment.duration)
            self.origins.append((self.origins[-1][0] + x, self.origins[-1][1] + y))

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return self.starts[-1]

    def reference(self, t: float) -> Reference:
        """Desired pose, velocity and acceleration in W at time ``t`` [s]."""
        psi = float(self.start_pose[2])
        if t >= self.duration:
            x, y = self.origins[-1]
            return Reference(np.array([x, y, psi]), np.zeros(3), np.zeros(3))
        k = max(0, bisect.bisect_right(self.starts, t) - 1)
        x, y, vx, vy, ax, ay = self.segments[k].evaluate(max(0.0, t - self.starts[k]))
        ox, oy = self.origins[k]
        return Reference(np.array([ox + x, oy + y, psi]), np.array([vx, vy, 0.0]),
                         np.array([ax, ay, 0.0]))


def trajectory_from_table(table: Table) -> Trajectory:
    """Build a :class:`Trajectory` from a ``[trajectory]`` config table.

    Keys: ``start_pose = [x, y, psi_deg]`` (default 0s) and ``[[trajectory.segments]]``
    tables with ``kind`` and the kind's keys (module docstring).
    """
    table.reject_unknown({"start_pose", "segments"})
    start = table.numbers("start_pose", 3, [0.0, 0.0, 0.0])
    raw = table.raw("segments")
    if not isinstance(raw, list) or not raw:
        raise table.error("segments", "must be a non-empty list of tables", raw)
    segments = []
    for index, data in enumerate(raw):
        if not isinstance(data, dict):
            raise table.error(f"segments[{index}]", "must be a table", data)
        segments.append(_segment(Table(data, table.path, f"{table.key('segments')}[{index}].")))
    return Trajectory(segments, (start[0], start[1], math.radians(start[2])))


_KEYS = {
    "line": {"kind", "duration", "speed", "direction_deg", "ramp"},
    "sine": {"kind", "duration", "speed", "amplitude", "wavelength", "direction_deg", "ramp"},
    "circle": {"kind", "duration", "speed", "radius", "direction_deg", "turn", "ramp"},
    "waypoints": {"kind", "points"},
    "hold": {"kind", "duration"},
}
MAX_SPEED = 2.0  # [m/s] the vehicle's limit: faster trajectories are rejected
MAX_DURATION = 1e6  # [s] per segment
MIN_LENGTH = 0.01   # [m] smallest radius or wavelength
MAX_EXTENT = 1e4    # [m] largest amplitude, radius or wavelength


def _segment(t: Table):
    kind = t.string("kind", choices=tuple(_KEYS))
    t.reject_unknown(_KEYS[kind])
    if kind == "waypoints":
        points = t.raw("points")
        if not isinstance(points, list) or len(points) < 2 or not all(
                isinstance(p, list) and len(p) == 3 for p in points):
            raise t.error("points", "must be a list of at least two [t, x, y] entries", points)
        array = np.array(points, dtype=float)
        if not np.all(np.isfinite(array)) or array[0, 0] != 0.0 or np.any(np.diff(array[:, 0]) <= 0):
            raise t.error("points", "times must start at 0 and increase; values finite", points)
        speeds = np.linalg.norm(np.diff(array[:, 1:], axis=0), axis=1) / np.diff(array[:, 0])
        if speeds.max() > MAX_SPEED:
            raise t.error("points", f"implies {speeds.max():.2f} m/s, above {MAX_SPEED} m/s", points)
        return Waypoints(tuple(array[:, 0]), tuple(map(tuple, array[:, 1:] - array[0, 1:])))
    duration = t.number("duration", low=0.0, strict_low=True, high=MAX_DURATION)
    if kind == "hold":
        return Hold(duration)
    speed = t.number("speed", low=0.0, high=MAX_SPEED)
    direction = math.radians(t.number("direction_deg", 0.0))
    ramp = t.number("ramp", 0.0, low=0.0, high=duration)
    if kind == "line":
        return Line(duration, speed, direction, ramp)
    if kind == "sine":
        return Sine(duration, speed, t.number("amplitude", low=0.0, high=MAX_EXTENT),
                    t.number("wavelength", low=MIN_LENGTH, high=MAX_EXTENT), direction, ramp)
    left = t.string("turn", "left", choices=("left", "right")) == "left"
    return Circle(duration, speed, t.number("radius", low=MIN_LENGTH, high=MAX_EXTENT), direction,
                  left, ramp)
