"""Desired trajectories: timed segments chained end to end, heading held constant.

Every segment gives, at local time ``tau`` in ``[0, duration]``, the position offset
from its own start, the velocity and the acceleration in the world frame W
(analytically; no numerical differentiation). A :class:`Trajectory` chains them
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

    def evaluate(self, tau: float):
        s, v, a = _progress(tau, self.speed, self.ramp)
        axis = np.array([math.cos(self.direction), math.sin(self.direction)])
        return s * axis, v * axis, a * axis


@dataclass(frozen=True)
class Sine:
    duration: float
    speed: float
    amplitude: float
    wavelength: float
    direction: float = 0.0
    ramp: float = 0.0

    def evaluate(self, tau: float):
        s, v, a = _progress(tau, self.speed, self.ramp)
        k = 2.0 * math.pi / self.wavelength
        lateral = self.amplitude * math.sin(k * s)
        lateral_rate = self.amplitude * k * math.cos(k * s) * v
        lateral_accel = self.amplitude * k * (math.cos(k * s) * a - k * math.sin(k * s) * v * v)
        axis = np.array([math.cos(self.direction), math.sin(self.direction)])
        normal = np.array([-axis[1], axis[0]])
        return (s * axis + lateral * normal, v * axis + lateral_rate * normal,
                a * axis + lateral_accel * normal)


@dataclass(frozen=True)
class Circle:
    duration: float
    speed: float
    radius: float
    direction: float = 0.0
    left: bool = True
    ramp: float = 0.0

    def evaluate(self, tau: float):
        s, v, a = _progress(tau, self.speed, self.ramp)
        turn = 1.0 if self.left else -1.0
        angle = s / self.radius                                   # swept angle [rad]
        heading = self.direction + turn * angle                   # direction of motion
        centre = self.radius * np.array([-math.sin(self.direction), math.cos(self.direction)]) * turn
        radial = np.array([math.sin(heading), -math.cos(heading)]) * turn  # centre -> point
        tangent = np.array([math.cos(heading), math.sin(heading)])
        position = centre + self.radius * radial
        return position, v * tangent, a * tangent - (v * v / self.radius) * radial


@dataclass(frozen=True)
class Waypoints:
    times: tuple      # (n,) [s] from 0, increasing
    points: tuple     # (n, 2) [m] relative to the segment start

    @property
    def duration(self) -> float:
        return self.times[-1]

    def evaluate(self, tau: float):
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
        return position - p[0], velocity, accel


@dataclass(frozen=True)
class Hold:
    duration: float

    def evaluate(self, tau: float):
        return np.zeros(2), np.zeros(2), np.zeros(2)


class Trajectory:
    """Segments chained from ``start_pose`` (x, y, psi) in W; heading constant.

    Before t = 0 and after the end the reference holds still at the end points.
    """

    def __init__(self, segments: list, start_pose=(0.0, 0.0, 0.0)):
        if not segments:
            raise InputError("segments", "a trajectory needs at least one segment")
        self.segments = list(segments)
        self.start_pose = np.asarray(start_pose, dtype=float)
        self.starts = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])
        origins = [self.start_pose[:2].copy()]
        for segment in self.segments:
            origins.append(origins[-1] + segment.evaluate(segment.duration)[0])
        self.origins = origins

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return float(self.starts[-1])

    def reference(self, t: float) -> Reference:
        """Desired pose, velocity and acceleration in W at time ``t`` [s]."""
        if t >= self.duration:
            return Reference(np.array([*self.origins[-1], self.start_pose[2]]), np.zeros(3), np.zeros(3))
        if t <= 0.0:
            k, tau = 0, 0.0
        else:
            k = int(np.searchsorted(self.starts, t, side="right") - 1)
            tau = t - self.starts[k]
        position, velocity, accel = self.segments[k].evaluate(tau)
        return Reference(np.array([*(self.origins[k] + position), self.start_pose[2]]),
                         np.array([velocity[0], velocity[1], 0.0]),
                         np.array([accel[0], accel[1], 0.0]))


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
    duration = t.positive("duration")
    if kind == "hold":
        return Hold(duration)
    speed = t.number("speed", low=0.0, high=MAX_SPEED)
    direction = math.radians(t.number("direction_deg", 0.0))
    ramp = t.number("ramp", 0.0, low=0.0, high=duration)
    if kind == "line":
        return Line(duration, speed, direction, ramp)
    if kind == "sine":
        return Sine(duration, speed, t.nonnegative("amplitude"), t.positive("wavelength"), direction, ramp)
    left = t.string("turn", "left", choices=("left", "right")) == "left"
    return Circle(duration, speed, t.positive("radius"), direction, left, ramp)
