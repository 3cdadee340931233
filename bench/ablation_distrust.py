"""Ablation: the estimator told which wheel never to trust (an upper bound, not a mode).

::

    python -m bench.ablation_distrust configs/scenarios/paper-4096.toml --seed 0
                                      [--modes pinv,qp] [--wheel 1]

Runs each mode twice on the numpy backend: as shipped, and with the estimator's
hysteresis forced to hold ``--wheel``'s two joints out of the subset in every frame
(``SlipEstimator._hold`` replaced in the worker process; the subset choice then
prefers, as for any held joint, the best subset without them whenever the other
joints pass the consensus test together: docs/estimator.md, N4). On the paper
scenarios wheel 1 sits on mu 0-0.02 for the whole run, so this is what an estimator
that had learned to distrust it could reach at best; the difference to the shipped
run is the drift that wheel's unnoticed small slips cause (docs/results.md, "Why the
oracle gap is where it is"). Prints the mean tracking error E [cm] of each run.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys

import numpy as np


def _run(job: tuple[str, int, str, int | None]) -> tuple[str, int | None, float]:
    """One run in a worker: (config, seed, mode, wheel or None) -> (mode, wheel, E [cm])."""
    path, seed, mode, wheel = job
    if wheel is not None:
        from allocator.estimation import estimator

        joints = slice(2 * (wheel - 1), 2 * wheel)  # roll and steer of the wheel
        init = estimator.SlipEstimator.__init__

        def held_init(self, *args, **kwargs) -> None:
            init(self, *args, **kwargs)
            self.hold_time = max(self.hold_time, 1e-9)  # so that the hysteresis runs
            self._held[joints] = True

        def hold(self, *_args) -> None:
            self._held[:] = False
            self._held[joints] = True

        estimator.SlipEstimator.__init__ = held_init  # type: ignore[method-assign]
        estimator.SlipEstimator._hold = hold  # type: ignore[method-assign]
    from pcv_sim.experiment import load_experiment, run_mode

    experiment = load_experiment(path)
    settings = dataclasses.replace(experiment.settings, backend="numpy")
    experiment = dataclasses.replace(experiment, seed=seed, settings=settings)
    return mode, wheel, 100 * float(np.mean(run_mode(experiment, mode).error))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("config", help="experiment file")
    parser.add_argument("--seed", type=int, default=None, help="default: the file's")
    parser.add_argument("--modes", default="pinv,qp")
    parser.add_argument("--wheel", type=int, default=1, choices=(1, 2, 3, 4))
    args = parser.parse_args(argv)
    from pcv_sim.experiment import load_experiment

    seed = load_experiment(args.config).seed if args.seed is None else args.seed
    modes = args.modes.split(",")
    jobs = [(args.config, seed, m, w) for m in modes for w in (None, args.wheel)]
    print(f"# {args.config}, seed {seed}, numpy backend; mean E [cm]")
    print(f"| mode | as shipped | wheel {args.wheel} never trusted |")
    print("|---|---:|---:|")
    with multiprocessing.get_context("spawn").Pool(
        2, maxtasksperchild=1
    ) as pool:  # a fresh worker per run: a patch ends with it
        results = {(m, w): e for m, w, e in pool.map(_run, jobs)}
    for m in modes:
        print(f"| {m} | {results[m, None]:.3f} | {results[m, args.wheel]:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
