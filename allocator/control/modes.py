"""The controller modes: an ablation from the classic baseline to ours
(:mod:`allocator.control.controller` has the table)."""

from __future__ import annotations

CONTROLLER_MODES = ("naive", "pd", "pinv", "qp")
