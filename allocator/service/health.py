"""Health counters of a node: what it rejected and why, and the events an operator
watches (fallbacks, missed deadlines, watchdog trips, restarts).

A counter is a :class:`CounterKey`: a :class:`CounterKind` (what it counts) and a
reason, named ``"<kind>: <reason>"`` in the report and the log (``"encoders: stale
seq"``, ``"fallback: fallback_infeasible"``). :meth:`Health.count` logs the first ten
occurrences of a counter and then each tenfold (100th, 1000th, ...), so a flood of bad
input cannot flood the log; the counts themselves are exact. Counting and reporting
are thread-safe (a node counts on its control loop and answers health queries on
another thread).
:meth:`Health.report` is the JSON object served on ``pcv/<vehicle>/health``
(docs/service.md) and printed by ``pcv health``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from enum import StrEnum
from typing import TYPE_CHECKING, Any, NamedTuple

from allocator.errors import shown_text

if TYPE_CHECKING:
    import zenoh

HEALTH_VERSION = 1  #: the ``version`` of :meth:`Health.report`


class CounterKind(StrEnum):
    """What a health counter counts: input rejected on a key (the value is the key's
    suffix, ``pcv/<vehicle>/<key>``), or an event the node saw."""

    ENCODERS = "encoders"  #: rejected encoder frames
    TRAJECTORY = "trajectory"  #: rejected trajectory updates
    MODE = "mode"  #: rejected mode requests
    TORQUES = "torques"  #: rejected torque commands (the plant node)
    STATE = "state"  #: rejected allocator states (the plant node)
    FALLBACK = "fallback"  #: allocations that fell back to the pseudo-inverse, by status
    DEADLINE = "deadline"  #: compute over the period, missed plant deadlines
    PLANT = "plant"  #: the plant's watchdog tripped, its token went away
    WATCHDOG = "watchdog"  #: the plant's own watchdog tripped (the plant node)
    RESTART = "restart"  #: the node started over (plant restarted, joined a running one)
    GLITCH = "glitch"  #: a held frame not followed, dropped
    GAP = "gap"  #: the estimator restarted after a silence
    INTERNAL = "internal"  #: an unexpected error, or unsafe torques replaced by zeros

    @property
    def is_rejected_input(self) -> bool:
        """True for the kinds that count rejected input (:data:`REJECTED_KINDS`)."""
        return self in REJECTED_KINDS


#: the kinds of counters that count rejected input
REJECTED_KINDS = frozenset(
    {
        CounterKind.ENCODERS,
        CounterKind.TRAJECTORY,
        CounterKind.MODE,
        CounterKind.TORQUES,
        CounterKind.STATE,
    }
)


class CounterKey(NamedTuple):
    """One health counter: its kind and the reason (free text, e.g. ``"stale seq"``)."""

    kind: CounterKind
    reason: str

    @property
    def name(self) -> str:
        """``"<kind>: <reason>"``, the counter's name in the report and the log."""
        return f"{self.kind}: {self.reason}"


def _worth_logging(before: int, after: int) -> bool:
    """The count went from ``before`` to ``after`` past one of the first ten or a power
    of ten (100, 1000, ...)."""
    return before < 10 or math.floor(math.log10(after)) > math.floor(math.log10(before))


class Health:
    """Counters of one node.

    Args:
        node: the node's role, ``"allocator"`` or ``"plant"``.
        vehicle: the vehicle id.
        logger: where :meth:`count` logs.
    """

    def __init__(self, node: str, vehicle: str, logger: logging.Logger):
        self.node, self.vehicle, self._log = node, vehicle, logger
        self.counts: Counter[CounterKey] = Counter()
        self.started = time.time()
        self._lock = threading.Lock()

    def count(
        self,
        kind: CounterKind,
        reason: str,
        detail: object = "",
        level: int = logging.WARNING,
        times: int = 1,
    ) -> int:
        """Add ``times`` (one) to the counter ``(kind, reason)``; log it (throttled, see
        the module docstring). Returns the count so far."""
        key = CounterKey(CounterKind(kind), reason)
        with self._lock:
            before = self.counts[key]
            n = self.counts[key] = before + times
        if _worth_logging(before, n):
            verb = "rejected " if key.kind.is_rejected_input else ""
            shown = shown_text(str(detail))  # a 5 MB value costs a line of log, not 5 MB
            self._log.log(level, "%s%s (%s); %d so far", verb, key.name, shown, n)
        return n

    def _snapshot(self) -> dict[CounterKey, int]:
        with self._lock:
            return dict(self.counts)

    def named_counts(self) -> dict[str, int]:
        """The counts by name (``"<kind>: <reason>"``), sorted by name."""
        return dict(sorted((key.name, n) for key, n in self._snapshot().items()))

    def rejected(self) -> dict[str, int]:
        """The counts of rejected input, by name (``"<kind>: <reason>"``)."""
        return {key.name: n for key, n in self._snapshot().items() if key.kind.is_rejected_input}

    def report(self, **extra: Any) -> dict[str, Any]:
        """The health JSON object: ``{"version", "node", "vehicle", "uptime_s",
        "counts", "rejected_total", ...extra}`` (``counts`` by name, sorted)."""
        return {
            "version": HEALTH_VERSION,
            "node": self.node,
            "vehicle": self.vehicle,
            "uptime_s": round(time.time() - self.started, 3),
            "counts": self.named_counts(),
            "rejected_total": sum(self.rejected().values()),
            **extra,
        }

    def summary(self) -> str:
        return ", ".join(f"{k}: {n}" for k, n in self.named_counts().items()) or "none"


def query_health(zenoh_config: zenoh.Config, vehicle: str, timeout: float = 5.0) -> dict[str, Any]:
    """The health report of the allocator node of ``vehicle`` (``pcv health``): opens a
    session, waits for an answer.

    Raises:
        NodeNotAnswering: no answer within ``timeout`` [s].
    """
    from allocator.service.waits import wait_for_node
    from allocator.service.zenoh_config import open_session

    with open_session(zenoh_config) as session:
        report = wait_for_node(session, vehicle, timeout)
        assert report is not None  # no stop event: only an answer or the timeout ends the wait
        return report


def format_health(report: dict) -> str:
    """``report`` as lines for a terminal."""
    lines = [
        f"{report['node']} {report['vehicle']}: up {report['uptime_s']:.1f} s, "
        f"{report.get('answered', 0)} frame(s) answered, mode {report.get('mode')}, "
        f"solver {report.get('solver')}, last seq {report.get('last_seq')}",
        f"rejected inputs: {report['rejected_total']}",
    ]
    lines += [f"  {name}: {count}" for name, count in report["counts"].items()]
    return "\n".join(lines)
