"""One mode of an experiment over Zenoh: an allocator node and a plant node as spawned
processes on a free loopback port, lockstep (``pcv compare --transport zenoh``)."""

from __future__ import annotations

import logging
import multiprocessing
import threading
from typing import TYPE_CHECKING, Any

from allocator.errors import ServiceRunError

if TYPE_CHECKING:
    import multiprocessing.queues

    from allocator.evaluation.run_record import RunRecord

log = logging.getLogger("pcv.compare")


def _zenoh_allocator_process(
    path: str,
    mode: str,
    vehicle: str,
    listen: str,
    stop: threading.Event,
    level: int,
    cpu: int | None = None,
) -> None:
    """Child of ``compare --transport zenoh``: the allocator node (session opened here);
    ``stop`` is a multiprocessing Event (a threading.Event's interface); ``cpu``: pinned
    there (``pcv serve --cpu``)."""
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    from allocator.service.node import serve
    from allocator.service.node_config import load_node_config
    from allocator.service.zenoh_config import loopback_config

    serve(load_node_config(path, vehicle, mode), loopback_config(listen=[listen]), stop, cpu=cpu)


def _zenoh_plant_process(
    path: str,
    mode: str,
    duration: float | None,
    vehicle: str,
    connect: str,
    results: multiprocessing.queues.Queue[tuple[str, Any]],
    level: int,
) -> None:
    """Child of ``compare --transport zenoh``: the plant node, lockstep, logging the run."""
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    from allocator.service.zenoh_config import loopback_config
    from sim.experiment import load_experiment
    from sim.plant_node import record_lockstep

    try:
        experiment = load_experiment(path)
        if duration is not None:
            experiment = experiment.with_duration(duration)
        results.put(
            ("ok", record_lockstep(experiment, mode, loopback_config(connect=[connect]), vehicle))
        )
    except Exception as exc:  # reported to the parent, which fails the run
        results.put(("error", f"{type(exc).__name__}: {exc}"))


def run_mode_zenoh(
    path: str, mode: str, duration: float | None, vehicle: str = "pcv-1"
) -> RunRecord:
    """One mode over Zenoh: allocator and plant nodes as spawned processes on a free
    loopback port, lockstep; returns the plant's
    :class:`~allocator.evaluation.run_record.RunRecord`."""
    import queue

    from allocator.service.zenoh_config import endpoint, free_port

    context = multiprocessing.get_context("spawn")
    where = endpoint(free_port())
    stop, results = context.Event(), context.Queue()
    level = logging.getLogger().getEffectiveLevel()
    allocator = context.Process(
        target=_zenoh_allocator_process,
        name=f"allocator-{mode}",
        args=(path, mode, vehicle, where, stop, level),
    )
    plant = context.Process(
        target=_zenoh_plant_process,
        name=f"plant-{mode}",
        args=(path, mode, duration, vehicle, where, results, level),
    )
    allocator.start()
    plant.start()
    try:
        while True:
            try:
                status, value = results.get(timeout=1.0)
                break
            except queue.Empty:
                if not plant.is_alive() or not allocator.is_alive():
                    status, value = "error", "a node process exited without a result"
                    break
    finally:
        stop.set()
        for process in (plant, allocator):
            process.join(10.0)
            if process.is_alive():
                log.warning("%s did not stop; terminating it", process.name)
                process.terminate()
                process.join(5.0)
    if status != "ok":
        raise ServiceRunError(f"mode {mode} over zenoh: {value}")
    return value
