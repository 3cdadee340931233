"""Opt-in process tuning (allocator/service/process_tuning.py): ``--cpu`` and
``--realtime`` of ``pcv serve`` / ``pcv plant``, and the frozen start-up heap."""

import gc
import logging
import os

import pytest

from allocator.errors import InputError
from allocator.service import process_tuning
from allocator.service.process_tuning import freeze_gc, pin_to_cpu, request_realtime_priority


@pytest.fixture
def restore_affinity():
    affinity = os.sched_getaffinity(0)
    yield
    os.sched_setaffinity(0, affinity)


def test_pin_to_cpu_runs_the_process_on_that_cpu_only(restore_affinity):
    cpu = max(os.sched_getaffinity(0))
    pin_to_cpu(cpu)
    assert os.sched_getaffinity(0) == {cpu}


def test_a_cpu_the_process_may_not_use_is_a_one_line_input_error(restore_affinity):
    missing = (os.cpu_count() or 1) + 7
    with pytest.raises(InputError, match=rf"^--cpu: {missing} is not a CPU this process may use"):
        pin_to_cpu(missing)
    with pytest.raises(InputError, match=r"^--cpu: -1 is not a CPU"):
        pin_to_cpu(-1)


def test_realtime_priority_refused_warns_once_and_keeps_the_scheduling(monkeypatch, caplog):
    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(process_tuning.os, "sched_setscheduler", refuse)
    with caplog.at_level(logging.WARNING, logger="pcv.tuning"):
        assert request_realtime_priority() is False
    assert [r.getMessage() for r in caplog.records] == [
        "--realtime: SCHED_FIFO not granted ([Errno 1] Operation not permitted); "
        "ordinary scheduling"
    ]


def test_freeze_gc_moves_the_live_heap_out_of_the_collections():
    try:
        freeze_gc()
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
