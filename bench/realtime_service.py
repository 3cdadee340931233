"""The service in realtime, as the benchmarks run it: an allocator node (``pcv serve``'s
code) in a spawned process and the plant node (``pcv plant --clock realtime``'s code) on
the wall clock, over Zenoh on 127.0.0.1 (:func:`allocator.service.zenoh_config.loopback_config`).

Shared by ``bench/bench_realtime.py`` (the plant in the bench process) and
``bench/bench_soak.py`` (the plant in a process of its own too).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import os
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import multiprocessing.context
    import multiprocessing.synchronize

    from pcv_sim.experiment import Experiment
    from pcv_sim.plant_node import RealtimeStep

#: [s] the allocator process's wait to stop on its event before it is terminated
STOP_TIMEOUT = 10.0


def realtime_experiment(config: str, duration: float, period: float) -> Experiment:
    """The experiment of ``config`` with ``duration`` [s] and the plant's control period
    set to ``period`` [s] (the physics step unchanged)."""
    from pcv_sim.experiment import load_experiment

    experiment = load_experiment(config)
    return dataclasses.replace(
        experiment,
        duration=duration,
        plant_config=dataclasses.replace(experiment.plant_config, control_period=period),
    )


def allocator_node(
    path: str,
    mode: str,
    vehicle: str,
    listen: str,
    period: float,
    stop: Any,
    cpu: int | None = None,
    realtime: bool = False,
    spin: float | None = None,
) -> None:
    """The allocator node of ``path`` with its control period set to ``period`` [s],
    listening on ``listen``, until ``stop`` (an event) is set (a process target); ``spin``:
    ``pcv serve --spin`` (None: the node's default)."""
    logging.basicConfig(level=logging.WARNING)
    from allocator.service.node import serve
    from allocator.service.node_config import load_node_config
    from allocator.service.zenoh_config import loopback_config

    config = dataclasses.replace(load_node_config(path, vehicle, mode), period=period)
    serve(config, loopback_config(listen=[listen]), stop, cpu=cpu, realtime=realtime, spin=spin)


def start_allocator(
    context: multiprocessing.context.SpawnContext,
    config: str,
    mode: str,
    vehicle: str,
    listen: str,
    period: float,
    stop: multiprocessing.synchronize.Event,
    cpu: int | None = None,
    realtime: bool = False,
    target: Any = allocator_node,
    spin: float | None = None,
) -> multiprocessing.context.SpawnProcess:
    """:func:`allocator_node` (or ``target``, with the same arguments) started in a
    process of ``context``."""
    process = context.Process(
        target=target,
        name="allocator",
        args=(config, mode, vehicle, listen, period, stop, cpu, realtime, spin),
    )
    process.start()
    return process


def stop_process(process: Any, stop: Any, timeout: float = STOP_TIMEOUT) -> None:
    """Set ``stop`` and wait for ``process`` to end; terminate it after ``timeout`` [s],
    kill it 5 s later."""
    stop.set()
    if process.pid is None:  # never started
        return
    process.join(timeout)
    if process.is_alive():
        process.terminate()
        process.join(5.0)
    if process.is_alive():
        process.kill()
        process.join(5.0)


def run_plant_realtime(
    experiment: Experiment,
    connect: str,
    vehicle: str,
    stop: Any,
    on_step: RealtimeStep | None = None,
    cpu: int | None = None,
    realtime: bool = False,
    spin: float | None = None,
) -> tuple[dict[str, int], dict[str, int]]:
    """The plant node of ``experiment`` on the realtime clock, connected to ``connect``,
    for the experiment's duration (fewer periods if ``stop``, an event, is set):
    :meth:`pcv_sim.plant_node.PlantNode.run_realtime`. ``cpu``, ``realtime``: this process
    pinned and asking for SCHED_FIFO, both undone after the run (and the frozen heap
    unfrozen); ``spin``: ``pcv plant --spin`` (None: the node's default).

    Returns:
        the run's counts (``periods``, ``on_time``, ``late``, ``held``,
        ``missed_deadlines``, and ``spin_backoffs``: how often the plant's spin found its
        CPU contended) and the plant's health counters by name.
    """
    import zenoh

    from allocator.service.process_tuning import freeze_gc, tune_process
    from allocator.service.zenoh_config import loopback_config
    from pcv_sim.plant_node import PlantNode

    steps = round(experiment.duration / experiment.plant_config.control_period)
    affinity, policy = os.sched_getaffinity(0), os.sched_getscheduler(0)
    try:
        tune_process(cpu, realtime)
        with zenoh.open(loopback_config(connect=[connect])) as session:
            node = PlantNode(session, experiment, vehicle, spin=spin)
            freeze_gc()
            try:
                counts = node.run_realtime(steps, stop, on_step)
                counts["spin_backoffs"] = node.spin.backoffs
            finally:
                node.close()
    finally:
        os.sched_setaffinity(0, affinity)
        if os.sched_getscheduler(0) != policy:
            os.sched_setscheduler(0, policy, os.sched_param(0))
        gc.unfreeze()
    return counts, node.health.named_counts()


def parse_cpus(parser: argparse.ArgumentParser, text: str | None) -> tuple[int, int] | None:
    """``--cpus PLANT,ALLOCATOR`` as two CPU numbers (None if not given)."""
    if text is None:
        return None
    try:
        plant, allocator = (int(c) for c in text.split(","))
    except ValueError:
        parser.error(f"--cpus {text}: two CPU numbers, PLANT,ALLOCATOR (e.g. 0,1)")
    return plant, allocator
