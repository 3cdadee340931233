"""``Controller.step`` on both backends (numpy and compiled), one run, and the cold start.

Prints two markdown tables:

* per mode (qp/daqp first): p50 and p99 [us] of ``Controller.step`` for the numpy and the
  compiled backend on the same frames, the ratios compiled / numpy, and the figures in
  numpy-op units: one unit is the median time of a trivial numpy call, ``np.add(x, x)``
  on a 3-vector, measured in the same run (docs/performance.md). The backends and the
  unit are measured in alternating blocks of frames, so that a change of machine load
  affects all of them alike;
* the compiled qp/daqp period by stage: ``_core.Period.step_profiled`` (the clock read
  inside the C++ call between the input checks, estimator, law, allocation (of it daqp's
  C solve) and the result objects) on the same frames, and the whole ``Controller.step``
  (the rest is Python and the call into C++), p50 and p99 [us] and p50 in numpy-op units;
* cold start per backend: a fresh ``python -c`` doing ``import allocator``, loading the
  vehicle, building a Controller and its first ``step`` [s], timed inside the process
  (from before the import) and as the whole process (interpreter start included); the
  median of ``--starts`` processes.

    python bench/bench_controller.py [--samples 5000] [--starts 5]

Frames (as bench/bench_compiled_kernels.py): a smooth path with the casters following
it, positions quantized to encoder counts, rates from count differences, wheel 1
slipping every other half second. Timings on shared 2-core machines are noisy: compare
rows and ratios of the same run.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from allocator import Controller, Reference, load_vehicle
from allocator.control.backend import CONTROLLER_BACKENDS
from allocator.control.modes import CONTROLLER_MODES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_compiled_kernels import DT, WARMUP, frames

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"
BLOCK = 250  # frames per block of the alternation

COLD_START = """
import time
start = time.perf_counter()
import numpy as np
import allocator
from allocator import Controller, Reference, load_vehicle
vehicle = load_vehicle({vehicle!r})
controller = Controller(vehicle, "qp", backend={backend!r})
zero = np.zeros(3)
controller.step(np.zeros(8), np.full(8, 0.1), 1e-3, Reference(zero, zero, zero))
print(time.perf_counter() - start)
"""


def step_times(mode: str, data, reference) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per-call times [us] of Controller.step per backend and of the unit, the first
    WARMUP frames dropped; blocks of BLOCK frames alternate between them."""
    controllers = {
        b: Controller(load_vehicle(VEHICLE), mode, backend=b) for b in CONTROLLER_BACKENDS
    }
    times = {b: np.empty(len(data)) for b in CONTROLLER_BACKENDS}
    unit_times = np.empty(len(data))
    unit = np.ones(3)
    clock = time.perf_counter
    for first in range(0, len(data), BLOCK):
        block = range(first, min(first + BLOCK, len(data)))
        for backend, controller in controllers.items():
            step, out = controller.step, times[backend]
            for i in block:
                q, qdot = data[i]
                start = clock()
                step(q, qdot, DT, reference)
                out[i] = clock() - start
        for i in block:
            start = clock()
            np.add(unit, unit)
            unit_times[i] = clock() - start
    return {b: t[WARMUP:] * 1e6 for b, t in times.items()}, unit_times[WARMUP:] * 1e6


STAGES = (
    "input checks",
    "estimator",
    "law",
    "allocation (QP build, solve, checks)",
    "  of it daqp's C solve",
    "result objects",
)


def stage_times(data, reference) -> dict[str, np.ndarray]:
    """Per-call times [us] of the compiled qp/daqp period's stages (``step_profiled``, one
    controller) and of ``Controller.step`` (another, on the same frames), the first WARMUP
    frames dropped."""
    profiled, plain = (
        Controller(load_vehicle(VEHICLE), "qp", backend="compiled") for _ in range(2)
    )
    core = profiled._compiled.core  # the _core.Period of the mode
    stages = np.empty((len(data), len(STAGES)))
    whole = np.empty(len(data))
    clock = time.perf_counter
    for i, (q, qdot) in enumerate(data):
        _, seconds = core.step_profiled(q, qdot, DT, reference, profiled.naive_pose)
        stages[i] = seconds
        start = clock()
        plain.step(q, qdot, DT, reference)
        whole[i] = clock() - start
    rows = {name: stages[WARMUP:, k] * 1e6 for k, name in enumerate(STAGES)}
    rows["Controller.step (the whole period)"] = whole[WARMUP:] * 1e6
    return rows


def cold_start(backend: str, starts: int) -> tuple[float, float]:
    """Median in-process and whole-process seconds of a fresh process's first step."""
    code = COLD_START.format(vehicle=str(VEHICLE), backend=backend)
    inside, whole = [], []
    for _ in range(starts):
        begin = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
        )
        whole.append(time.perf_counter() - begin)
        inside.append(float(out.stdout.split()[-1]))
    return float(np.median(inside)), float(np.median(whole))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--starts", type=int, default=5, help="fresh processes per backend")
    args = parser.parse_args()
    vehicle = load_vehicle(VEHICLE)
    data = frames(vehicle, args.samples)
    reference = Reference(np.zeros(3), np.array([0.2, 0.0, 0.0]), np.zeros(3))
    rows, units = [], []
    for mode in ("qp", *[m for m in CONTROLLER_MODES if m != "qp"]):
        times, unit_times = step_times(mode, data, reference)
        unit = float(np.median(unit_times))
        units.append(unit)
        rows.append((mode, times, unit))
    print(
        f"# Controller.step, numpy vs compiled backend: {args.samples} frames back to back, "
        f"Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"one numpy op (`np.add(x, x)`, x (3,)) = {min(units):.2f}-{max(units):.2f} us"
    )
    print(
        "| mode | numpy p50 [us] | numpy p99 [us] | compiled p50 [us] | compiled p99 [us] "
        "| ratio p50 | ratio p99 | numpy p50 [ops] | compiled p50 [ops] | compiled p99 [ops] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for mode, times, unit in rows:
        ref, mine = times["numpy"], times["compiled"]
        p50n, p99n, p50c, p99c = (
            float(np.percentile(t, p)) for t, p in ((ref, 50), (ref, 99), (mine, 50), (mine, 99))
        )
        name = "**qp/daqp**" if mode == "qp" else mode
        print(
            f"| {name} | {p50n:.1f} | {p99n:.1f} | {p50c:.1f} | {p99c:.1f} | {p50c / p50n:.3f} "
            f"| {p99c / p99n:.3f} | {p50n / unit:.0f} | {p50c / unit:.0f} | {p99c / unit:.0f} |"
        )
    print()
    unit = rows[0][2]  # the qp run's
    print(
        "# compiled qp/daqp period by stage (`_core.Period.step_profiled` on the same frames; "
        "the whole `Controller.step` minus the stages is Python and the call into C++)"
    )
    print("| stage | p50 [us] | p99 [us] | p50 [ops] |")
    print("|---|---:|---:|---:|")
    for name, t in stage_times(data, reference).items():
        p50, p99 = float(np.percentile(t, 50)), float(np.percentile(t, 99))
        print(f"| {name} | {p50:.2f} | {p99:.2f} | {p50 / unit:.1f} |")
    print()
    print(
        f"# cold start: a fresh process, `import allocator` + vehicle + Controller(qp) + the first "
        f"step; median of {args.starts}"
    )
    print("| backend | in process [s] | whole process [s] |")
    print("|---|---:|---:|")
    for backend in CONTROLLER_BACKENDS:
        inside, whole = cold_start(backend, args.starts)
        print(f"| {backend} | {inside:.3f} | {whole:.3f} |")


if __name__ == "__main__":
    main()
