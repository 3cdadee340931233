"""bench.bench_state_encode on a few periods of the paper's scenario."""

from __future__ import annotations

from bench import bench_state_encode


def test_it_prints_the_three_costs_and_their_ratio(capsys):
    assert bench_state_encode.main(["--periods", "5", "--repeats", "2"]) == 0
    out = capsys.readouterr().out
    rows = {line.split(" | ")[0][2:]: line for line in out.splitlines() if line.startswith("| ")}
    names = ("AllocatorState.from_period", "wire.encode (compiled writer)", "protobuf's writer")
    for name in names:
        assert float(rows[name].split(" | ")[1].rstrip(" |")) > 0.0
    assert "protobuf / compiled" in rows
