"""Ablation: the estimator told which wheel never to trust (an upper bound, not a mode).

::

    python -m bench.ablation_distrust configs/scenarios/paper-4096.toml --seed 0
                                      [--modes pinv,qp] [--wheel 1]

Runs each mode twice on the numpy backend: as shipped, and with the estimator's
hysteresis forced to hold a wheel's two joints out of the subset in every frame
(``SlipEstimator`` patched in the worker process; the subset choice then prefers, as for
any held joint, the best subset without them whenever the other joints pass the
consensus test together: docs/estimator.md, N4). On the paper scenarios wheel 1 sits on
mu 0-0.02 for the whole run, so this is what an estimator that knew from the first
period which wheel to distrust could reach at best; the shipped distrust learns it from
the friction estimate (``[controller.friction] distrust_below``, eq. N8). Prints the
mean tracking error E [cm] of each run.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys

import numpy as np


def _patch_always(wheel: int) -> None:
    """``--rule always``: ``wheel``'s joints held in every frame (the hysteresis off)."""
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


def _run(job: tuple[str, int, str, bool, int]) -> tuple[str, bool, float]:
    """One run in a worker: (config, seed, mode, patched, wheel) -> (mode, patched,
    E [cm])."""
    path, seed, mode, patched, wheel = job
    if patched:
        _patch_always(wheel)
    from pcv_sim.experiment import load_experiment, run_mode

    experiment = load_experiment(path)
    settings = dataclasses.replace(experiment.settings, backend="numpy")
    experiment = dataclasses.replace(experiment, seed=seed, settings=settings)
    return mode, patched, 100 * float(np.mean(run_mode(experiment, mode).error))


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
    jobs = [(args.config, seed, m, patched, args.wheel) for m in modes for patched in (False, True)]
    what = f"wheel {args.wheel} never trusted"
    print(f"# {args.config}, seed {seed}, numpy backend; mean E [cm]")
    print(f"| mode | as shipped | {what} |")
    print("|---|---:|---:|")
    with multiprocessing.get_context("spawn").Pool(
        2, maxtasksperchild=1
    ) as pool:  # a fresh worker per run: a patch ends with it
        results = {(m, patched): e for m, patched, e in pool.map(_run, jobs)}
    for m in modes:
        print(f"| {m} | {results[m, False]:.3f} | {results[m, True]:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
