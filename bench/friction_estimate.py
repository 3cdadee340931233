"""The qp mode with and without the friction estimate in its pyramids, and pinv, on
experiment files (by default the scenario suite, configs/scenarios/): mean error E and
the fraction of periods in which some wheel slips, one seed (each file's own).

    python3 -m bench.friction_estimate [FILES...] [--duration S] [--margin M] [--runs A,B]

Prints one markdown row per file: pinv, qp (configured mu), qp with
``[controller.friction] use_in_qp = true`` (docs/estimator.md, "Friction").
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from pcv_sim.experiment import Experiment, load_experiment, run_mode

SUITE = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
#: (column, mode, use_in_qp)
RUNS = (("pinv", "pinv", False), ("qp", "qp", False), ("qp + mu estimate", "qp", True))


def with_friction(experiment: Experiment, use_in_qp: bool, margin: float | None) -> Experiment:
    """``experiment`` with the friction estimate used by the qp mode or not."""
    friction = dataclasses.replace(experiment.settings.friction, use_in_qp=use_in_qp)
    if margin is not None:
        friction = dataclasses.replace(friction, margin=margin)
    settings = dataclasses.replace(experiment.settings, friction=friction)
    return dataclasses.replace(experiment, settings=settings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--duration", type=float, default=None, help="[s] simulated time")
    parser.add_argument("--margin", type=float, default=None, help="[-] the pyramids' margin")
    parser.add_argument(
        "--runs", default=",".join(name for name, _, _ in RUNS), help="columns to run, by name"
    )
    args = parser.parse_args()
    runs = [run for run in RUNS if run[0] in args.runs.split(",")]
    files = args.files or sorted(SUITE.glob("*.toml"))
    header = " | ".join(f"{name} E [cm] / slip" for name, _, _ in runs)
    print(f"| scenario | {header} |")
    print("|---|" + "---:|" * len(runs))
    for path in files:
        experiment = load_experiment(path)
        if args.duration is not None:
            experiment = experiment.with_duration(args.duration)
        cells = []
        for _, mode, use in runs:
            metrics = run_mode(with_friction(experiment, use, args.margin), mode).metrics()
            cells.append(
                f"{metrics['mean_error_m'] * 100:.3f} / {metrics['slip_excited_fraction']:.3f}"
                + (f" ({metrics['fallbacks']} fallbacks)" if metrics["fallbacks"] else "")
            )
        print(f"| {experiment.name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
