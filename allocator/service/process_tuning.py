"""Opt-in process tuning for a node's control loop: CPU pinning, realtime priority and
the garbage collector (``pcv serve`` / ``pcv plant`` ``--cpu N`` and ``--realtime``;
docs/performance.md, "Realtime").

Call :func:`tune_process` before the Zenoh session opens: the threads Zenoh's runtime
starts inherit the calling thread's CPU affinity and scheduling policy. Nothing here
is applied by default (a shared machine keeps its ordinary scheduling).
"""

from __future__ import annotations

import gc
import logging
import os

from allocator.errors import InputError

log = logging.getLogger("pcv.tuning")

#: SCHED_FIFO priority asked for by ``--realtime`` (1 lowest .. 99 highest; low enough
#: that the kernel's own threads stay above it)
REALTIME_PRIORITY = 10


def pin_to_cpu(cpu: int) -> None:
    """Run this process (and the threads it starts from now on) on CPU ``cpu`` only.

    Raises:
        InputError: ``cpu`` is not a CPU of this machine this process may run on.
    """
    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, ValueError, OverflowError):
        online = os.cpu_count() or 1
        raise InputError(
            "--cpu", f"{cpu} is not a CPU this process may use (0..{online - 1})"
        ) from None


def request_realtime_priority(priority: int = REALTIME_PRIORITY) -> bool:
    """Ask for SCHED_FIFO at ``priority``; True if granted. When not permitted (no
    CAP_SYS_NICE, or not Linux), one warning and the process keeps its scheduling."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        log.warning("--realtime: SCHED_FIFO not granted (%s); ordinary scheduling", exc)
        return False
    return True


def freeze_gc() -> None:
    """Move every object alive now into the collector's permanent generation
    (``gc.freeze``): the start-up heap (models, plant, sessions) is no longer traversed
    by the collections the loop's allocations trigger, which stay short."""
    gc.collect()
    gc.freeze()


def tune_process(cpu: int | None = None, realtime: bool = False) -> None:
    """``--cpu`` and ``--realtime``: pin to ``cpu`` if given, ask for SCHED_FIFO if
    ``realtime``. Before the Zenoh session opens (module docstring)."""
    if cpu is not None:
        pin_to_cpu(cpu)
    if realtime:
        request_realtime_priority()
