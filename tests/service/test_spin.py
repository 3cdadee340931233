"""The nodes' spin (allocator.service.spin): bounded, and off while the CPU is contended.

A fake clock stands beside the real one: each reading advances it by a poll's time, and
a scheduled reading jumps as a preempted thread's would.
"""

from __future__ import annotations

import itertools
import math

import pytest

from allocator.service.spin import MAX_BACKOFF, MIN_BACKOFF, PREEMPTED, Spin

POLL = 2e-6  # [s] one poll on an uncontended CPU


class Clock:
    """Advances by :data:`POLL` per reading, by ``jumps[i]`` more at the i-th reading."""

    def __init__(self, start: float = 100.0, jumps: dict[int, float] | None = None) -> None:
        self.now, self.readings, self.jumps = start, 0, jumps or {}

    def __call__(self) -> float:
        self.now += POLL + self.jumps.get(self.readings, 0.0)
        self.readings += 1
        return self.now


def never() -> None:
    return None


def test_a_spin_returns_what_comes_and_is_bounded_by_its_budget_and_until():
    calls = []

    def third() -> str | None:
        calls.append(1)
        return "frame" if len(calls) == 3 else None

    spin = Spin(1e-3, Clock())
    assert spin.poll(third, math.inf) == "frame" and len(calls) == 3
    clock = Clock()
    spin = Spin(1e-3, clock)
    assert spin.poll(never, math.inf) is None
    assert 1e-3 <= clock.now - 100.0 <= 1e-3 + 3 * POLL  # the budget, then it stops
    clock = Clock()
    spin = Spin(1.0, clock)
    assert spin.poll(never, 100.0 + 1e-4) is None
    assert clock.now - 100.0 <= 1e-4 + 3 * POLL  # not past until
    assert spin.backoffs == 0


def test_a_zero_budget_never_spins():
    calls = []
    spin = Spin(0.0, Clock())
    assert spin.poll(lambda: calls.append(1), math.inf) is None
    assert calls == [] and spin.allowance() == 0.0


def test_a_preempted_spin_backs_off_then_spins_again():
    clock = Clock(jumps={5: 2 * PREEMPTED})  # another process took the CPU
    spin = Spin(2e-3, clock)
    assert spin.poll(never, math.inf) is None
    preempted_at = clock.now
    assert spin.backoffs == 1
    assert spin.allowance(preempted_at + 0.5 * MIN_BACKOFF) == 0.0  # backing off
    assert spin.allowance(preempted_at + MIN_BACKOFF) == 2e-3  # over: spins again


def test_the_back_off_doubles_while_the_cpu_stays_contended_up_to_its_cap():
    spin = Spin(2e-3)
    now, lengths = 0.0, []
    for _ in range(12):  # contended again at each first spin after a back-off
        while spin.allowance(now) == 0.0:
            now += 1e-3
        start = now
        spin.contended(now)
        while spin.allowance(now) == 0.0:
            now += 1e-3
        lengths.append(now - start)
    assert lengths[0] == pytest.approx(MIN_BACKOFF, abs=2e-3)
    assert lengths[1] == pytest.approx(2 * MIN_BACKOFF, abs=2e-3)
    assert lengths[-1] == pytest.approx(MAX_BACKOFF, abs=2e-3)
    assert all(b >= a - 2e-3 for a, b in itertools.pairwise(lengths))


def test_contention_long_after_the_last_back_off_starts_from_the_shortest():
    spin = Spin(2e-3)
    now = 0.0
    for _ in range(4):  # each at the end of the last back-off: 0.1, 0.2, 0.4, 0.8 s
        spin.contended(now)
        while spin.allowance(now) == 0.0:
            now += 1e-3
    later = now + 1000.0  # a clean while later
    spin.contended(later)
    assert spin.allowance(later + 0.5 * MIN_BACKOFF) == 0.0
    assert spin.allowance(later + MIN_BACKOFF) == 2e-3
    assert spin.backoffs == 5


@pytest.mark.parametrize("budget", [-1e-3, math.nan])
def test_a_bad_budget_is_refused(budget: float):
    with pytest.raises(ValueError, match="spin"):
        Spin(budget)


def test_the_yield_after_a_put_is_off_while_backing_off_and_without_a_spin(monkeypatch):
    yields = []
    monkeypatch.setattr("allocator.service.spin.os.sched_yield", lambda: yields.append(1))
    clock = Clock()
    spin = Spin(2e-3, clock)
    spin.yield_cpu()
    assert yields == [1]
    spin.contended(clock.now)
    spin.yield_cpu()  # backing off: the CPU is another process's too
    assert yields == [1]
    Spin(0.0, Clock()).yield_cpu()  # --spin 0: the node never yields
    assert yields == [1]
