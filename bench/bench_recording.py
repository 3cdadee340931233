"""What recording and replay cost (allocator/recording/, allocator/recording/replay.py).

::

    python -m bench.bench_recording [--config configs/paper.toml] [--mode pinv] [--duration 10]

(a) Recording overhead: ``--duration`` simulated seconds of ``--mode`` in process
    (``pcv_sim.experiment.run_mode``) with a :class:`~allocator.recording.run_recorder.RunRecorder` as
    its ``on_step`` hook, once per file layout (one record per message, the default,
    and zstd chunks, ``--compress``). Per control period, the recorder's own wall time
    (encode and check 5 messages and 3 poses, write, flush) against the unrecorded
    loop body of the same period (``RunRecord.step_time``: controller, plant step,
    truth): p50 and p99 in us and as a ratio.
(b) File size per simulated minute: the file's size / ``--duration`` * 60.
(c) Replay speed: :func:`allocator.recording.replay.replay` of the default-layout file in modes
    pinv and qp: frames per second of the replay loop (decode the frame, estimator,
    law, allocation), and the largest torque difference from the recorded commands.

Prints markdown tables (docs/performance.md, "Recording and replay").
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import tempfile
from pathlib import Path

import numpy as np

from allocator.recording.reader import read_recording
from allocator.recording.replay import replay
from allocator.recording.run_recorder import RunRecorder
from pcv_sim.experiment import load_experiment, run_mode

ROOT = Path(__file__).resolve().parents[1]


def _us(values) -> tuple[float, float]:
    values = np.asarray(values) * 1e6
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    parser.add_argument("--mode", default="pinv")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    args = parser.parse_args()
    experiment = dataclasses.replace(load_experiment(args.config), duration=args.duration)
    print(
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}; "
        f"{args.config}, mode {args.mode}, {args.duration:g} s simulated "
        f"({round(args.duration / experiment.plant_config.control_period)} periods)\n"
    )
    with tempfile.TemporaryDirectory() as folder:
        files = {}
        print(
            "| layout | recorder p50 / p99 [us] | unrecorded period p50 / p99 [us] "
            "| ratio p50 / p99 | file [MB per simulated minute] |"
        )
        print("|---|---:|---:|---:|---:|")
        for layout, compress in (("one record per message", False), ("zstd chunks", True)):
            path = Path(folder) / f"{'chunks' if compress else 'plain'}.mcap"
            recorder = RunRecorder(experiment, args.mode, path, compress=compress)
            try:
                record = run_mode(experiment, args.mode, on_step=recorder)
            finally:
                recorder.close()
            files[layout] = path
            write, step = np.array(recorder.write_time), record.step_time
            ratio = write / step
            (w50, w99), (s50, s99) = _us(write), _us(step)
            megabytes = path.stat().st_size / 1e6 / args.duration * 60
            print(
                f"| {layout} | {w50:.0f} / {w99:.0f} | {s50:.0f} / {s99:.0f} | "
                f"{np.percentile(ratio, 50):.2f} / {np.percentile(ratio, 99):.2f} | "
                f"{megabytes:.1f} |"
            )
        recording = read_recording(files["one record per message"])
        print(
            "\n| replay mode | frames | frames/s | max abs torque difference from the "
            "recorded [N m] |"
        )
        print("|---|---:|---:|---:|")
        for mode in ("pinv", "qp"):
            result = replay(recording, mode)
            print(
                f"| {mode} | {result.frames} | {result.frames / result.wall:.0f} | "
                f"{result.max_torque_difference():.3g} |"
            )


if __name__ == "__main__":
    main()
