"""Benchmarks: scripts that print the figures of docs/performance.md and docs/reliability.md.
Run each from the repository root as a module, e.g. ``python3 -m bench.bench_core``."""
