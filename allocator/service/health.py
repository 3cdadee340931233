"""Health counters of a node: what it rejected and why, and the events an operator
watches (fallbacks, missed deadlines, watchdog trips, restarts).

A counter is a name, ``"<what>: <reason>"`` by convention (``"encoders: stale seq"``,
``"fallback: fallback_infeasible"``). :meth:`Health.count` logs the first ten
occurrences of a name and then each tenfold (100th, 1000th, ...), so a flood of bad
input cannot flood the log; the counts themselves are exact.
:meth:`Health.report` is the JSON object served on ``pcv/<vehicle>/health``
(docs/service.md) and printed by ``pcv health``.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter

HEALTH_VERSION = 1  #: the ``version`` of :meth:`Health.report`


def _worth_logging(count: int) -> bool:
    return count <= 10 or 10 ** round(math.log10(count)) == count


class Health:
    """Counters of one node.

    Args:
        node: the node's role, ``"allocator"`` or ``"plant"``.
        vehicle: the vehicle id.
        logger: where :meth:`count` logs.
    """

    def __init__(self, node: str, vehicle: str, logger: logging.Logger):
        self.node, self.vehicle, self._log = node, vehicle, logger
        self.counts: Counter[str] = Counter()
        self.started = time.time()

    def count(self, name: str, detail: object = "", level: int = logging.WARNING) -> int:
        """Add one to ``name``; log it (throttled, see the module docstring)."""
        self.counts[name] += 1
        n = self.counts[name]
        if _worth_logging(n):
            verb = "rejected " if name.split(":")[0] in REJECTED_KINDS else ""
            self._log.log(level, "%s%s (%s); %d so far", verb, name, detail, n)
        return n

    def rejected(self) -> dict[str, int]:
        """The counts of rejected input, by ``"<what>: <reason>"``."""
        return {k: n for k, n in self.counts.items() if k.split(":")[0] in REJECTED_KINDS}

    def report(self, **extra) -> dict:
        """The health JSON object: ``{"version", "node", "vehicle", "uptime_s",
        "counts", "rejected_total", ...extra}`` (``counts`` sorted by name)."""
        return {"version": HEALTH_VERSION, "node": self.node, "vehicle": self.vehicle,
                "uptime_s": round(time.time() - self.started, 3),
                "counts": dict(sorted(self.counts.items())),
                "rejected_total": sum(self.rejected().values()), **extra}

    def summary(self) -> str:
        return ", ".join(f"{k}: {n}" for k, n in sorted(self.counts.items())) or "none"


#: the ``<what>`` of counters that count rejected input
REJECTED_KINDS = ("encoders", "trajectory", "mode", "torques", "state")


def query_health(zenoh_config, vehicle: str, timeout: float = 5.0) -> dict:
    """The health report of the allocator node of ``vehicle`` (``pcv health``): opens a
    session, waits for an answer.

    Raises:
        NodeNotAnswering: no answer within ``timeout`` [s].
    """
    from allocator.service.waits import wait_for_node
    from allocator.service.zenoh_config import open_session

    with open_session(zenoh_config) as session:
        return wait_for_node(session, vehicle, timeout)


def format_health(report: dict) -> str:
    """``report`` as lines for a terminal."""
    lines = [f"{report['node']} {report['vehicle']}: up {report['uptime_s']:.1f} s, "
             f"{report.get('answered', 0)} frame(s) answered, mode {report.get('mode')}, "
             f"solver {report.get('solver')}, last seq {report.get('last_seq')}",
             f"rejected inputs: {report['rejected_total']}"]
    lines += [f"  {name}: {count}" for name, count in report["counts"].items()]
    return "\n".join(lines)
