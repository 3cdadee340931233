"""Faults injected into the running service and the controller, and what survived.

::

    python -m bench.faults [--config configs/paper.toml] [--duration 10] [--seeds 3]

(a) Link faults: for each seed, a ``pcv serve`` node (mode qp) in a spawned process and
    the experiment's DART plant here, ``--duration`` simulated seconds through
    :class:`pcv_sim.fault_link.FaultyLink` (5 % of the frames dropped, 5 % duplicated,
    5 % delayed behind the next one). Counts the faults injected, the frames answered
    (each frame that went through in order must be, exactly once), commands that
    answered nothing waited for, rejections the allocator's health reports, torque
    commands beyond the motor limits, and the largest tracking error.
(b) Encoder glitches: the experiment in process (mode qp), one joint's rate off by
    20-50 rad/s in one frame every 100 ms (a random joint and sign); the pose the
    controller feeds back against the plant's truth, with and without the glitches,
    and the same for the naive odometry (least squares on all 8 joints) integrated
    from the same frames.

The allocator killed and restarted under the realtime plant, and the plant restarted
under a running allocator, are tests (``pytest tests/service/test_faults.py``).
Every session is loopback-only (``allocator.service.zenoh_config.loopback_config``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import multiprocessing
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

FAULTS = dict(drop=0.05, duplicate=0.05, delay=0.05)


def link_faults(config: str, duration: float, seed: int) -> dict:
    import zenoh

    from allocator.service.waits import wait_for_node
    from allocator.service.zenoh_config import endpoint, free_port, loopback_config
    from pcv_sim.experiment import load_experiment
    from pcv_sim.fault_link import LinkFaults, run_faulty_link
    from pcv_sim.zenoh_run import _zenoh_allocator_process

    experiment = dataclasses.replace(load_experiment(config), duration=duration)
    steps = round(duration / experiment.plant_config.control_period)
    vehicle = f"faults-{seed}"
    where = endpoint(free_port())
    context = multiprocessing.get_context("spawn")
    stop = context.Event()
    process = context.Process(
        target=_zenoh_allocator_process, args=(config, "qp", vehicle, where, stop, logging.ERROR)
    )
    process.start()
    try:
        with zenoh.open(loopback_config(connect=[where])) as session:
            wait_for_node(session, vehicle, timeout=60.0)
            run = run_faulty_link(
                experiment, session, vehicle, LinkFaults(**FAULTS, seed=seed), steps
            )
    finally:
        stop.set()
        process.join(10.0)
        if process.is_alive():
            process.terminate()
    limit = experiment.vehicle.torque_max
    applied = run.torques[~np.isnan(run.torques[:, 0])]
    return {
        "injected": run.link["dropped"] + run.link["duplicated"] + run.link["delayed"],
        **run.link,
        "answered": run.answered,
        "expected": run.link["sent"] + run.link["duplicated"],
        "unexpected": run.unexpected,
        "rejected": run.health["rejected_total"],
        "over_limit": int((np.abs(applied) > limit + 1e-9).any(axis=1).sum()),
        "max_error_cm": 100 * float(run.error.max()),
    }


def encoder_glitches(config: str, duration: float, seed: int) -> dict:
    from allocator.control.controller import Controller
    from allocator.estimation.odometry import integrate_pose
    from allocator.service.node_config import load_node_config
    from pcv_sim.experiment import load_experiment

    experiment = load_experiment(config)
    node = load_node_config(config, mode="qp")
    steps = round(duration / experiment.plant_config.control_period)
    dt = experiment.plant_config.control_period
    rng = np.random.default_rng(seed)
    every = round(0.1 / dt)
    glitches = {
        k: (int(rng.integers(8)), float(rng.choice([-1, 1]) * rng.uniform(20, 50)))
        for k in range(every, steps, every)
    }

    def run(glitch: bool):
        plant = experiment.build_plant()
        controller = Controller.from_settings(
            node.vehicle, "qp", node.settings, pose=node.start_pose
        )
        naive = np.array(node.start_pose, dtype=float)
        frame = plant.reset(experiment.seed)
        fed, naive_poses, truth = [], [], []
        for k in range(steps):
            rates = frame.rates.copy()
            if glitch and k in glitches:
                joint, spike = glitches[k]
                rates[joint] += spike
            out = controller.step(
                frame.positions, rates, dt, experiment.trajectory.reference(k * dt)
            )
            integrate_pose(naive, out.estimate.twist_naive, dt)
            fed.append(out.pose)
            naive_poses.append(naive.copy())
            frame = plant.step(out.torques)
            truth.append(plant.truth().pose)
        plant.close()
        truth = np.array(truth)

        def error_mm(poses):  # the pose of frame k is the plant's before step k
            return 1e3 * float(np.hypot(*(np.array(poses)[1:, :2] - truth[:-1, :2]).T).max())

        return error_mm(fed), error_mm(naive_poses)

    (fed, naive), (clean, clean_naive) = run(True), run(False)
    return {
        "glitches": len(glitches),
        "error_mm": fed,
        "clean_error_mm": clean,
        "naive_error_mm": naive,
        "naive_clean_error_mm": clean_naive,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    print(
        f"# (a) link faults, mode qp, {args.duration:g} s per seed, "
        f"drop/duplicate/delay {FAULTS['drop']:.0%}/{FAULTS['duplicate']:.0%}/"
        f"{FAULTS['delay']:.0%}"
    )
    print(
        "| seed | faults injected (drop / dup / delay) | frames answered / expected | "
        "unexpected commands | rejected by the allocator | commands over the limits | "
        "max error [cm] |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for seed in range(1, args.seeds + 1):
        r = link_faults(args.config, args.duration, seed)
        print(
            f"| {seed} | {r['injected']} ({r['dropped']} / {r['duplicated']} / {r['delayed']}) | "
            f"{r['answered']} / {r['expected']} | {r['unexpected']} | {r['rejected']} | "
            f"{r['over_limit']} | {r['max_error_cm']:.2f} |",
            flush=True,
        )
    print(
        f"\n# (b) encoder glitches, mode qp, {args.duration:g} s: one rate spike of 20-50 rad/s "
        "every 100 ms"
    )
    print(
        "| seed | glitches | fed-back pose: max error vs truth, glitches / none [mm] | "
        "naive odometry: same [mm] |"
    )
    print("|---:|---:|---:|---:|")
    for seed in range(1, args.seeds + 1):
        r = encoder_glitches(args.config, args.duration, seed)
        print(
            f"| {seed} | {r['glitches']} | {r['error_mm']:.2f} / {r['clean_error_mm']:.2f} | "
            f"{r['naive_error_mm']:.2f} / {r['naive_clean_error_mm']:.2f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
