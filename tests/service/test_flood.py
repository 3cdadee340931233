"""A frame flood does not starve the lockstep loop or grow the node's memory (issue 14,
item 2): the paper's plant in lockstep against an allocator node while a flooder
publishes 150,000 frames on the node's encoder key at up to 100k frames/s, a replayed
valid frame or frames of other vehicles (``tests/helpers/flood.py``). Bounded in frames;
no timing assertions (``python -m bench.bench_flood`` gives the latencies of the
issue's full figure)."""

import pytest

from tests.helpers.flood import FLOOD_KINDS, run_flood

pytestmark = [pytest.mark.zenoh, pytest.mark.dart, pytest.mark.slow]

FRAMES = 150_000


@pytest.mark.parametrize("kind", FLOOD_KINDS)
def test_a_flood_leaves_the_lockstep_plant_answered_health_answering_and_memory_bounded(kind):
    result = run_flood(kind, 100_000, frames=FRAMES)
    seen = (
        f"{result.sent} sent at {result.rate:.0f}/s, {result.periods} periods, health "
        f"{len(result.health_latencies)} of {result.health_sent}, RSS +"
        f"{result.rss_growth / 1e6:.1f} MB, counts {result.counts}, error {result.error}"
    )
    assert result.error is None, seen  # the plant never waited out its command timeout
    assert result.sent == FRAMES, seen
    assert result.round_trips["during"] and result.round_trips["after"], seen  # answered
    assert result.answered >= result.periods, seen
    assert result.health_latencies, seen  # health queries answered during the flood
    assert result.rss_growth < 50e6, seen
    rejected = sum(n for name, n in result.counts.items() if name.startswith("encoders: "))
    if kind == "foreign":  # each told by its first bytes
        assert result.counts["encoders: another vehicle"] == FRAMES, seen
    else:  # every copy seen and counted: stale, held as a restart, or over the budget
        assert rejected >= FRAMES, seen
