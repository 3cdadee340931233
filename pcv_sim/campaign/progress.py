"""A campaign's progress: runs done of the total, failures, elapsed time and ETA.

On a terminal the line is redrawn in place (``\\r``); otherwise (a log file, CI) a
line is written every ``interval`` seconds and at the end.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def format_seconds(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min``."""
    seconds = max(0.0, seconds)
    if seconds < 60.0:
        return f"{seconds:.0f} s"
    if seconds < 3600.0:
        return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"
    return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60):02d} min"


class CampaignProgress:
    """Counts the runs of a campaign as they end and shows it.

    Args:
        total: the campaign's runs.
        skipped: runs already in the table (``--resume``), counted as done.
        stream: where to write (default stderr).
        live: redraw one line (default: whether ``stream`` is a terminal).
        interval: seconds between lines when not live.
        quiet: show nothing.
    """

    def __init__(
        self,
        total: int,
        skipped: int = 0,
        stream: TextIO | None = None,
        live: bool | None = None,
        interval: float = 5.0,
        quiet: bool = False,
    ):
        self.total, self.skipped = total, skipped
        self.stream = sys.stderr if stream is None else stream
        self.live = self.stream.isatty() if live is None else live
        self.interval, self.quiet = interval, quiet
        self.done = self.failed = 0
        self.start = self._last = time.perf_counter()

    @property
    def finished(self) -> int:
        """Runs in the table: skipped plus done in this session."""
        return self.skipped + self.done

    def eta(self) -> float | None:
        """Seconds left at this session's rate, None before the first run ends."""
        if self.done == 0:
            return None
        elapsed = time.perf_counter() - self.start
        return elapsed / self.done * (self.total - self.finished)

    def line(self) -> str:
        """``12/40 runs (30 %), 1 failed, 1 min 05 s, ETA 2 min 31 s``."""
        share = 100.0 * self.finished / self.total if self.total else 100.0
        width = 24
        filled = round(width * self.finished / self.total) if self.total else width
        eta = self.eta()
        return (
            f"[{'#' * filled}{'.' * (width - filled)}] {self.finished}/{self.total} runs "
            f"({share:.0f} %), {self.failed} failed, "
            f"{format_seconds(time.perf_counter() - self.start)}"
            + ("" if eta is None else f", ETA {format_seconds(eta)}")
        )

    def run_ended(self, ok: bool) -> None:
        """Count one run that ended (``ok``: with metrics, else with an error)."""
        self.done += 1
        self.failed += not ok
        self.tick(force=self.live)

    def tick(self, force: bool = False) -> None:
        """Show the line (live: every call; else every ``interval`` s)."""
        if self.quiet:
            return
        now = time.perf_counter()
        if self.live:
            self.stream.write("\r" + self.line())
        elif force or now - self._last >= self.interval:
            self.stream.write(self.line() + "\n")
        else:
            return
        self._last = now
        self.stream.flush()

    def close(self) -> None:
        """The final line (and the newline after a live bar)."""
        if self.quiet:
            return
        self.stream.write(("\r" if self.live else "") + self.line() + "\n")
        self.stream.flush()
