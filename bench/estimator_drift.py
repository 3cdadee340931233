"""Where the tracking error of the subset-estimator modes comes from.

Runs modes of an experiment in process and prints, per mode: mean E(t), the gap
between the estimated and the true pose at the end (dead-reckoning drift), the
gap between the estimated and the desired pose (what the law sees), how often each
of wheel 1's joints is left out of the estimate, and wheel 1's true contact slip.

    python -m bench.estimator_drift configs/paper.toml --duration 30 --modes pd,pinv,qp
"""

from __future__ import annotations

import argparse
import dataclasses
from multiprocessing import get_context

import numpy as np

from pcv_sim.experiment import load_experiment, run_mode


def analyse(args: tuple) -> dict:
    path, mode, duration = args
    experiment = dataclasses.replace(load_experiment(path), duration=duration)
    record = run_mode(experiment, mode)
    drift = np.hypot(*(record.estimated[:, :2] - record.actual[:, :2]).T)
    lag = np.hypot(*(record.estimated[:, :2] - record.desired[:, :2]).T)
    return {
        "mode": mode,
        "mean_error_cm": 100 * record.error.mean(),
        "drift_end_cm": 100 * drift[-1],
        "estimate_vs_desired_mm": 1000 * lag.mean(),
        "excluded": (~record.subset[:, :2]).mean(axis=0),
        "contact_slip_mm_s": 1000 * record.contact_slip[:, 0].mean(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("config")
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--modes", default="pd,pinv,qp")
    args = parser.parse_args()
    jobs = [(args.config, mode, args.duration) for mode in args.modes.split(",")]
    with get_context("spawn").Pool(2) as pool:
        rows = pool.map(analyse, jobs)
    print(f"# {args.config}, {args.duration:g} s")
    print(
        "| mode | mean E [cm] | estimate vs truth at the end [cm] | estimate vs desired, mean [mm] "
        "| roll_1 / steer_1 left out [%] | wheel 1 contact slip [mm/s] |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['mode']} | {r['mean_error_cm']:.3f} | {r['drift_end_cm']:.3f} | "
            f"{r['estimate_vs_desired_mm']:.2f} | {100 * r['excluded'][0]:.1f} / {100 * r['excluded'][1]:.1f} | "
            f"{r['contact_slip_mm_s']:.2f} |"
        )


if __name__ == "__main__":
    main()
