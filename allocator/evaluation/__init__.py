"""Evaluation of runs: the run record, tracking error E(t) (eq. 26) and metrics."""
