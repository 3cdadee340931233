"""Fuzzing for a bounded time: the protobuf decoders (every message kind) and the
config loaders (experiment and vehicle files) on mutated and random inputs; only
typed errors may come out (tests/helpers/fuzz_targets.py states the contract). The budget
is a fixed number of derandomized examples, so CI runs the same inputs every time;
``python3 -m bench.fuzz`` runs a larger budget and counts inputs and crashes."""

import pytest
from hypothesis import HealthCheck, given, settings

from allocator import wire
from tests.helpers import fuzz_targets as targets

BUDGET = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("kind", wire.KINDS)
def test_decoders_raise_only_message_errors(kind):
    @BUDGET
    @given(payload=targets.payloads(kind))
    def run(payload):
        targets.decode_target(kind, payload)

    run()


@pytest.fixture(scope="module")
def files():
    scratch = targets.LoaderFiles()
    yield scratch
    scratch.close()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("text", ["paper", "full"])
def test_experiment_loader_raises_only_config_errors(files, text):
    source = targets.EXPERIMENT_TEXT if text == "paper" else targets.FULL_EXPERIMENT_TEXT

    @settings(BUDGET, max_examples=120)
    @given(raw=targets.toml_texts(source))
    def run(raw):
        targets.experiment_target(files, raw)

    run()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_vehicle_loader_raises_only_config_errors(files):
    @settings(BUDGET, max_examples=120)
    @given(raw=targets.toml_texts(targets.VEHICLE_TEXT))
    def run(raw):
        targets.vehicle_target(files, raw)

    run()


def test_the_mutators_reach_both_outcomes(files):
    """The fuzz inputs are not all rejected at the first byte: some decode, some load."""
    from hypothesis import find

    for kind in ("encoder_frame", "trajectory"):
        find(
            targets.payloads(kind),
            lambda p, k=kind: targets.decode_target(k, p) == "accepted",
            settings=BUDGET,
        )
        find(
            targets.payloads(kind),
            lambda p, k=kind: targets.decode_target(k, p) == "rejected",
            settings=BUDGET,
        )
    find(
        targets.toml_texts(targets.EXPERIMENT_TEXT),
        lambda raw: targets.experiment_target(files, raw) == "accepted",
        settings=BUDGET,
    )
    find(
        targets.toml_texts(targets.VEHICLE_TEXT),
        lambda raw: targets.vehicle_target(files, raw) == "rejected",
        settings=BUDGET,
    )
