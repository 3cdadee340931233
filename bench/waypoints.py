"""A 10 000-point waypoints trajectory: compute per control period with the curve's
arrays rebuilt on every call (before issue 14) and precomputed once per segment
(now), in the same run.

    python3 -m bench.waypoints [--periods 2000] [--points 10000] [--rounds 3]

A period is what the allocator node does per frame: ``Trajectory.reference(t)``
then ``Controller.step`` (mode qp, the default backend), the vehicle held at rest
(zero rates). "before" replaces ``Waypoints.evaluate`` by the old one, which built
the times, points and slopes arrays from the segment's tuples on every call; both
variants run in alternating rounds on the same times, so a change of machine load
affects them alike. Prints a markdown table: median over the rounds of the mean
compute per period [ms] and of ``reference`` alone [us], and the ratio before / now.
Timings on shared machines are noisy: compare the rows of one run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from allocator import Controller, load_vehicle
from allocator.control.trajectory import Trajectory, Waypoints

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"


def waypoints(points: int) -> Waypoints:
    """``points`` timed points 0.5 s apart on a slow sine (0.1 m/s along x): within
    the trajectories' speed and acceleration limits; 240 KB of doubles at 10 000."""
    t = np.arange(points) * 0.5
    xy = np.stack([0.1 * t, 0.2 * np.sin(0.2 * t)], axis=1)
    return Waypoints(tuple(t.tolist()), tuple(map(tuple, xy.tolist())))


def evaluate_rebuilding(self: Waypoints, tau: float) -> tuple:
    """``Waypoints.evaluate`` before issue 14: the arrays rebuilt on every call."""
    t, p = np.asarray(self.times), np.asarray(self.points)
    slopes = np.zeros_like(p)
    slopes[1:-1] = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
    i = int(np.clip(np.searchsorted(t, tau, side="right") - 1, 0, len(t) - 2))
    h = t[i + 1] - t[i]
    u = (tau - t[i]) / h
    p0, p1, m0, m1 = p[i], p[i + 1], slopes[i] * h, slopes[i + 1] * h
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
    position = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1 - p[0]
    velocity = (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h
    accel = (s00 * p0 + s10 * m0 + s01 * p1 + s11 * m1) / h**2
    return (*position.tolist(), *velocity.tolist(), *accel.tolist())


def one_round(trajectory: Trajectory, controller: Controller, periods: int) -> tuple[float, float]:
    """Mean [s] per period of ``reference`` alone and of reference + step."""
    q, qdot, dt = np.zeros(8), np.zeros(8), 1e-3
    times = [k * dt for k in range(periods)]
    start = time.perf_counter()
    for t in times:
        trajectory.reference(t)
    reference = (time.perf_counter() - start) / periods
    start = time.perf_counter()
    for t in times:
        controller.step(q, qdot, dt, trajectory.reference(t))
    return reference, (time.perf_counter() - start) / periods


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=2000)
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    segment = waypoints(args.points)
    trajectory = Trajectory([segment])
    controller = Controller(load_vehicle(VEHICLE), "qp")
    # the identical curve either way (checked, not assumed)
    for tau in (0.0, 3.21, trajectory.duration / 2, trajectory.duration - 0.05):
        assert evaluate_rebuilding(segment, tau) == segment.evaluate(tau), tau
    now = Waypoints.evaluate
    results: dict[str, list[tuple[float, float]]] = {"before": [], "now": []}
    try:
        for _ in range(args.rounds):
            for name, evaluate in (("before", evaluate_rebuilding), ("now", now)):
                Waypoints.evaluate = evaluate  # type: ignore[method-assign]
                controller.reset()
                results[name].append(one_round(trajectory, controller, args.periods))
    finally:
        Waypoints.evaluate = now  # type: ignore[method-assign]
    rows = {
        name: (
            statistics.median(r for r, _ in rounds),
            statistics.median(p for _, p in rounds),
        )
        for name, rounds in results.items()
    }
    print(
        f"{args.points}-point waypoints trajectory, {args.periods} periods x {args.rounds} rounds"
        f" (mode qp, backend {controller.backend})\n"
    )
    print("| evaluation | reference(t) [us] | compute per period [ms] |")
    print("|---|---:|---:|")
    for name, (reference, period) in rows.items():
        label = "rebuilt per call (before)" if name == "before" else "precomputed (now)"
        print(f"| {label} | {1e6 * reference:.1f} | {1e3 * period:.3f} |")
    (rb, pb), (rn, pn) = rows["before"], rows["now"]
    print(f"| ratio before / now | {rb / rn:.1f}x | {pb / pn:.2f}x |")


if __name__ == "__main__":
    main()
