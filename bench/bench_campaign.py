"""What a campaign on Ray buys on one machine (pcv_sim/campaign/tasks.py).

::

    python -m bench.bench_campaign [--duration 50] [--seeds 4] [--cpus 2]

The same runs (the paper's scenario, ``--seeds`` seeds x modes pinv and qp: 8 runs of
``--duration`` simulated seconds, >= 5 s of wall time each at the default) twice, in
this one run of the benchmark:

(a) serially in this process (:func:`pcv_sim.campaign.tasks.run_spec` one after the other;
    dartpy and the controller's modules imported before the clock starts);
(b) as a campaign on a local Ray with ``--cpus`` workers (:class:`RayEngine`), rows
    written to a Parquet table as in ``pcv campaign``: the wall time of the runs alone
    (Ray already up) and with Ray's start and stop.

Prints the walls and the ratios campaign / serial (target <= 0.55 with 2 workers:
near-linear speedup, engine overhead <= 10 %), and checks that every run gave the
same deterministic metrics both ways. Absolute times depend on the machine's load:
compare within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from pcv_sim.campaign.spec import load_campaign
from pcv_sim.campaign.table import DETERMINISTIC_METRICS, RunTable
from pcv_sim.campaign.tasks import RayEngine, run_spec

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=50.0, help="simulated time per run [s]")
    parser.add_argument("--seeds", type=int, default=4, help="seeds (x 2 modes = the runs)")
    parser.add_argument("--cpus", type=int, default=2, help="workers of the local Ray")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.toml"
        path.write_text(
            f'name = "bench"\nexperiments = ["{ROOT / "configs" / "paper.toml"}"]\n'
            f'seeds = {args.seeds}\nmodes = ["pinv", "qp"]\nduration = {args.duration}\n'
        )
        campaign = load_campaign(path)
        runs = campaign.runs
        print(
            f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
            f"{platform.python_version()}; {len(runs)} runs of {args.duration:g} s simulated "
            f"(paper, seeds 0..{args.seeds - 1}, pinv and qp); load average {_load()}\n"
        )
        import dartpy  # noqa: F401  (the serial process starts warm)

        start = time.perf_counter()
        serial = {}
        for spec in runs:
            serial[spec.run_id] = run_spec(campaign.name, spec, campaign.timeout)
        serial_wall = time.perf_counter() - start
        run_walls = [row["wall_s"] for row in serial.values()]
        print(
            f"(a) serial, one process: {serial_wall:.1f} s "
            f"(runs {min(run_walls):.1f} .. {max(run_walls):.1f} s each); load {_load()}"
        )

        table = RunTable(Path(folder) / "runs")
        start = time.perf_counter()
        with RayEngine(cpus=args.cpus) as engine:
            started = time.perf_counter()
            counts = engine.run(campaign.name, runs, table, campaign.timeout)
            ran = time.perf_counter()
        total = time.perf_counter() - start
        runs_wall = ran - started
        print(
            f"(b) campaign, local Ray, {args.cpus} workers: runs {runs_wall:.1f} s, with Ray's "
            f"start ({started - start:.1f} s) and stop {total:.1f} s; {counts}; load {_load()}\n"
        )
        rows = {row["run_id"]: row for row in table.rows()}
        same = all(
            rows[run_id][key] == row[key]
            for run_id, row in serial.items()
            for key in DETERMINISTIC_METRICS
        )
        ideal = serial_wall / args.cpus
        print("| | wall [s] | campaign / serial | overhead over serial / workers |")
        print("|---|---:|---:|---:|")
        print(f"| serial | {serial_wall:.1f} | 1.00 | |")
        print(
            f"| campaign, runs | {runs_wall:.1f} | {runs_wall / serial_wall:.2f} "
            f"| {100 * (runs_wall / ideal - 1):+.0f} % |"
        )
        print(
            f"| campaign, with Ray start and stop | {total:.1f} | {total / serial_wall:.2f} "
            f"| {100 * (total / ideal - 1):+.0f} % |"
        )
        print(
            f"\ntarget campaign / serial <= 0.55: runs {'met' if runs_wall / serial_wall <= 0.55 else 'NOT met'}, "
            f"with start and stop {'met' if total / serial_wall <= 0.55 else 'NOT met'}; "
            f"deterministic metrics identical both ways: {same}"
        )


if __name__ == "__main__":
    main()
