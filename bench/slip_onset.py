"""What the estimator does around a slip onset: heading error, true slip, left-out joints.

::

    python -m bench.slip_onset configs/scenarios/paper-4096.toml --seed 3 --mode qp
                               [--start 7.5] [--end 9.5] [--step 0.25]
                               [--distrust-below 0.25] [--subset-order joints]

Runs one mode up to ``--end`` simulated seconds (compiled backend) and prints, per
``--step`` from ``--start``: the estimated minus the true heading at the step's end
[deg], per wheel the fraction of periods whose true contact slip exceeds 1 cm/s, per
joint the fraction of periods it was left out of the estimator's subset, the friction
estimate at the step's end and the fraction of periods each wheel was distrusted
(docs/estimator.md, eq. N8), the tracking error E at the step's end [cm] and the mean
estimated minus true body speed (vx, vy) over the step [mm/s]. docs/estimator.md quotes
it for paper-4096 seed 3.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("config", help="experiment file")
    parser.add_argument("--seed", type=int, default=None, help="default: the file's")
    parser.add_argument("--mode", default="qp")
    parser.add_argument("--start", type=float, default=7.5, help="[s]")
    parser.add_argument("--end", type=float, default=9.5, help="[s]")
    parser.add_argument("--step", type=float, default=0.25, help="[s]")
    parser.add_argument("--distrust-below", type=float, default=None, help="default: the file's")
    parser.add_argument("--subset-order", choices=("joints", "wheels"), default=None)
    args = parser.parse_args(argv)
    if not 0.0 <= args.start < args.end or args.step <= 0.0:
        parser.error("need 0 <= --start < --end and --step > 0")
    from allocator.evaluation.metrics import SLIPPING_CONTACT_SPEED
    from pcv_sim.experiment import load_experiment, run_mode

    experiment = load_experiment(args.config)
    settings = experiment.settings
    if args.distrust_below is not None:
        friction = dataclasses.replace(settings.friction, distrust_below=args.distrust_below)
        settings = dataclasses.replace(settings, friction=friction)
    if args.subset_order is not None:
        estimator = dataclasses.replace(settings.estimator, subset_order=args.subset_order)
        settings = dataclasses.replace(settings, estimator=estimator)
    seed = experiment.seed if args.seed is None else args.seed
    experiment = dataclasses.replace(experiment, seed=seed, duration=args.end, settings=settings)
    rows = []

    def on_step(k, frame, out, next_frame, truth) -> None:
        slip = np.hypot(truth.contact_slip[:, 0], truth.contact_slip[:, 1])
        rows.append(
            np.r_[
                out.pose[2] - truth.pose[2],
                slip > SLIPPING_CONTACT_SPEED,
                ~out.estimate.subset,
                out.friction.mu,
                out.friction.distrusted,
                out.twist[:2] - truth.twist[:2],
            ]
        )

    error = np.asarray(run_mode(experiment, args.mode, on_step=on_step).error)
    log = np.array(rows)
    period = experiment.plant_config.control_period
    print(f"# {args.config}, seed {seed}, {args.mode}")
    print(
        "| t [s] | heading error [deg] | slipping (wheels 1-4) | left out (joints 1-8) | mu "
        "| distrusted | E [cm] | speed error [mm/s] |"
    )
    print("|---:|---:|---|---|---|---|---:|---|")
    for t in np.arange(args.start, args.end - 1e-9, args.step):
        span = slice(round(t / period), min(round((t + args.step) / period), len(log)))
        if span.start >= span.stop:
            break
        part, last = log[span], log[span.stop - 1]
        print(
            f"| {t:.2f} | {np.degrees(last[0]):+.3f} | {part[:, 1:5].mean(0).round(2)} | "
            f"{part[:, 5:13].mean(0).round(1)} | {last[13:17].round(2)} | "
            f"{part[:, 17:21].mean(0).round(1)} | {100 * error[span.stop - 1]:.2f} | "
            f"{(1e3 * part[:, 21:23].mean(0)).round(3)} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
