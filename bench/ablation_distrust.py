"""Ablation: the estimator told which wheel never to trust (an upper bound, not a mode).

::

    python -m bench.ablation_distrust configs/scenarios/paper-4096.toml --seed 0
                                      [--modes pinv,qp] [--wheel 1] [--rule always]

Runs each mode twice on the numpy backend: as shipped, and with the estimator's
hysteresis forced to hold a wheel's two joints out of the subset (``SlipEstimator``
patched in the worker process; the subset choice then prefers, as for any held joint,
the best subset without them whenever the other joints pass the consensus test
together: docs/estimator.md, N4). ``--rule always``: ``--wheel`` in every frame.
``--rule friction`` (a prototype of a mechanism, issue 13): after each period, the wheel
whose online friction estimate is below :data:`LOW` times the nominal mu while every
other wheel's is at least :data:`OTHERS` times it, in the next frame (none otherwise). On the paper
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

#: ``--rule friction``: a wheel is distrusted while its friction estimate is below this
#: fraction of the nominal mu ...
LOW = 0.25
#: ... and every other wheel's at least this fraction
OTHERS = 0.5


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


def _patch_friction() -> None:
    """``--rule friction``: the hysteresis as shipped, plus the wheel the controller's
    friction estimate singles out (:data:`LOW`, :data:`OTHERS`) held in the next frame."""
    from allocator.control import controller
    from allocator.estimation import estimator

    init, hold = estimator.SlipEstimator.__init__, estimator.SlipEstimator._hold
    step = controller.Controller.step

    def distrusting_init(self, *args, **kwargs) -> None:
        init(self, *args, **kwargs)
        self.distrusted = None
        self.hold_time = self.hold_time or 1e-9  # so that the hysteresis runs

    def distrusting_hold(self, *args) -> None:
        hold(self, *args)
        if self.distrusted is not None:
            self._held[2 * self.distrusted : 2 * self.distrusted + 2] = True

    def distrusting_step(self, *args, **kwargs):
        out = step(self, *args, **kwargs)
        mu, nominal = self.friction.mu, self.friction.mu_nominal
        low = int(np.argmin(mu))
        others_high = (np.delete(mu, low) >= OTHERS * nominal).all()
        self.estimator.distrusted = low if mu[low] < LOW * nominal and others_high else None
        return out

    estimator.SlipEstimator.__init__ = distrusting_init  # type: ignore[method-assign]
    estimator.SlipEstimator._hold = distrusting_hold  # type: ignore[method-assign]
    controller.Controller.step = distrusting_step  # type: ignore[method-assign]


def _run(job: tuple[str, int, str, str | None, int]) -> tuple[str, bool, float]:
    """One run in a worker: (config, seed, mode, rule or None, wheel) -> (mode, patched,
    E [cm])."""
    path, seed, mode, rule, wheel = job
    if rule == "always":
        _patch_always(wheel)
    elif rule == "friction":
        _patch_friction()
    from pcv_sim.experiment import load_experiment, run_mode

    experiment = load_experiment(path)
    settings = dataclasses.replace(experiment.settings, backend="numpy")
    experiment = dataclasses.replace(experiment, seed=seed, settings=settings)
    return mode, rule is not None, 100 * float(np.mean(run_mode(experiment, mode).error))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("config", help="experiment file")
    parser.add_argument("--seed", type=int, default=None, help="default: the file's")
    parser.add_argument("--modes", default="pinv,qp")
    parser.add_argument("--wheel", type=int, default=1, choices=(1, 2, 3, 4))
    parser.add_argument("--rule", choices=("always", "friction"), default="always")
    args = parser.parse_args(argv)
    from pcv_sim.experiment import load_experiment

    seed = load_experiment(args.config).seed if args.seed is None else args.seed
    modes = args.modes.split(",")
    jobs = [(args.config, seed, m, r, args.wheel) for m in modes for r in (None, args.rule)]
    what = f"wheel {args.wheel} never trusted" if args.rule == "always" else "friction rule"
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
