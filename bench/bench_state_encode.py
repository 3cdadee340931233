"""The allocator state's per-period cost: build, compiled writer, protobuf's writer.

::

    python -m bench.bench_state_encode [--config configs/paper.toml] [--mode pinv]
                                       [--periods 200] [--repeats 200]

Runs ``--periods`` closed-loop periods in process (compiled backend) and keeps each
period's output; then, over those periods, times (warm, ``--repeats`` passes, median per
call) ``AllocatorState.from_period``, ``wire.encode("allocator_state", ...)`` (the
compiled writer, ``allocator/wire/fast_codec.py``) and protobuf's writer on the same
values (``to_message(...).SerializeToString()``), checks that both writers give the same
bytes, and prints the medians [us] and protobuf / compiled in one run
(docs/performance.md, "A compiled writer for the state").
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np


def _median_us(function, values, repeats: int) -> float:
    """Median over ``repeats`` passes of the mean time per call of ``function`` over
    ``values`` [us]."""
    passes = np.empty(repeats)
    for r in range(repeats):
        start = time.perf_counter()
        for value in values:
            function(value)
        passes[r] = (time.perf_counter() - start) / len(values)
    return 1e6 * float(np.median(passes))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default="configs/paper.toml")
    parser.add_argument("--mode", default="pinv")
    parser.add_argument("--periods", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args(argv)
    if args.periods < 1 or args.repeats < 1:
        parser.error("--periods and --repeats must be >= 1")
    from allocator import wire
    from allocator.wire import MessageKind
    from allocator.wire.codec import to_message
    from pcv_sim.experiment import load_experiment, run_mode

    experiment = load_experiment(args.config)
    period = experiment.plant_config.control_period
    experiment = dataclasses.replace(experiment, duration=args.periods * period)
    outputs = []

    def on_step(k, frame, out, next_frame, truth) -> None:
        outputs.append((frame.seq, frame.stamp, out))

    run_mode(experiment, args.mode, on_step=on_step)
    kind = MessageKind.ALLOCATOR_STATE

    def build(item):
        seq, stamp, out = item
        return wire.AllocatorState.from_period("pcv-1", seq, stamp, args.mode, "daqp", out)

    states = [build(item) for item in outputs]
    compiled = [wire.encode(kind, s) for s in states]
    reference = [to_message(kind, s).SerializeToString() for s in states]
    if compiled != reference:
        print("bench_state_encode: the two writers differ", file=sys.stderr)
        return 1
    t_build = _median_us(build, outputs, args.repeats)
    t_compiled = _median_us(lambda s: wire.encode(kind, s), states, args.repeats)
    t_reference = _median_us(
        lambda s: to_message(kind, s).SerializeToString(), states, args.repeats
    )
    print(f"# {args.config}, {args.mode}, {len(states)} periods, {args.repeats} passes; warm")
    print("| per period | median [us] |")
    print("|---|---:|")
    print(f"| AllocatorState.from_period | {t_build:.2f} |")
    print(f"| wire.encode (compiled writer) | {t_compiled:.2f} |")
    print(f"| protobuf's writer | {t_reference:.2f} |")
    print(f"| protobuf / compiled | {t_reference / t_compiled:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
