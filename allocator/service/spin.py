"""A bounded busy wait that backs off while its CPU is contended.

The service's nodes poll their inboxes for a while after answering instead of blocking
at once (``pcv serve --spin``, ``pcv plant --spin``): at 1 kHz the next message then
finds the loop running on a warm core. That wins only while each node has its core to
itself. Beside a CPU-bound process a spinning node is never a waking one, so at every
yield the scheduler runs the other process for a whole time slice and the node gets
only its fair share, which costs whole periods (docs/performance.md, "Beside one
CPU-bound process"); a node that blocks is woken ahead of the other process instead.

:class:`Spin` tells the two apart from the spin's own clock: between two polls of an
uncontended spin there are microseconds (a poll, a yield that returns at once or runs
this process's Zenoh thread for a few tens of microseconds); a gap of more than
:data:`PREEMPTED` means another process had the CPU. The spin then stops and the
node's waits block for a back-off of :data:`MIN_BACKOFF`, doubled each time the spin
is found contended again within :data:`MAX_BACKOFF` of a back-off's end, up to
:data:`MAX_BACKOFF`. Each try costs at most one preempted time slice, so beside a
CPU-bound process the node blocks nearly all the time; on an idle core the spin
rarely backs off (0-7 times a minute, each for 0.1 s: docs/performance.md, "The spin
that backs off").
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from typing import TypeVar

log = logging.getLogger("pcv.spin")

T = TypeVar("T")

#: [s] a gap between two polls longer than this means another process ran on the CPU
#: (the scheduler's time slice is ~0.75-3 ms; a Zenoh thread's delivery ~10-50 us)
PREEMPTED = 300e-6
#: [s] the first back-off after the spin is found contended
MIN_BACKOFF = 0.1
#: [s] the longest back-off (also the longest a node keeps blocking after the
#: contention has ended), and how long a back-off is remembered: a contention found
#: within this of the last back-off's end doubles it
MAX_BACKOFF = 10.0


class Spin:
    """A busy wait of at most ``budget`` [s] per call, off while its CPU is contended.

    Attributes:
        budget: the longest spin [s] of one call (0: never spin).
        backoffs: how many times the spin was found contended and backed off.
    """

    def __init__(self, budget: float, clock: Callable[[], float] = time.monotonic) -> None:
        if not budget >= 0.0:
            raise ValueError(f"spin: {budget!r} s, want a number >= 0")
        self.budget = budget
        self.backoffs = 0
        self._clock = clock
        self._resume = -float("inf")  # [s] the clock's time the current back-off ends
        self._backoff = MIN_BACKOFF  # [s] the current (or last) back-off's length

    def allowance(self, now: float | None = None) -> float:
        """How long [s] a wait may spin now: :attr:`budget`, or 0 while backing off."""
        now = self._clock() if now is None else now
        return self.budget if now >= self._resume else 0.0

    def poll(self, ready: Callable[[], T | None], until: float) -> T | None:
        """Call ``ready`` until it returns something other than None, for at most the
        :meth:`allowance` and not past ``until`` (the clock's time [s]), yielding the
        CPU between two calls (a runnable thread of this process on the CPU, the one
        delivering the message, runs at once). Returns what ``ready`` returned, None if
        the spin ended (its time is up, it is backing off, or it was found contended)."""
        clock = self._clock
        last = clock()
        end = min(until, last + self.allowance(last))
        while last < end:
            os.sched_yield()
            if (item := ready()) is not None:
                return item
            now = clock()
            if now - last > PREEMPTED:
                self.contended(now)
                return None
            last = now
        return None

    def yield_cpu(self) -> None:
        """Yield the CPU once, unless backing off or never spinning (budget 0): after a
        put, a Zenoh thread of this process on the same CPU sends the message now
        instead of after the caller's next work (docs/performance.md, "The yield after a
        put"). While backing off the CPU is contended, and a yield would hand it to the
        other process for a time slice."""
        if self.budget > 0.0 and self._clock() >= self._resume:
            os.sched_yield()

    def contended(self, now: float) -> None:
        """Back off: the spin found another process on its CPU at ``now`` [s]. The
        back-off doubles if this comes within :data:`MAX_BACKOFF` of the last one's end,
        else starts again from :data:`MIN_BACKOFF`."""
        soon = now - self._resume < MAX_BACKOFF
        self._backoff = min(2.0 * self._backoff, MAX_BACKOFF) if soon else MIN_BACKOFF
        self._resume = now + self._backoff
        self.backoffs += 1
        if self.backoffs == 1:
            log.info("spin: the CPU is contended, waits block while it is (--spin 0 to never spin)")
