"""Offline replay of recordings (allocator/recording/replay.py): a replay of an in-process run
in its own mode gives its torques back; another mode differs; the controller is
rebuilt from the attachments or a given config; ``pcv replay``."""

import dataclasses
import json

import numpy as np
import pytest

from allocator.cli.main import main
from allocator.recording.reader import read_recording
from allocator.recording.replay import replay
from allocator.recording.writer import RecordingError, RecordingWriter
from pcv_sim.experiment import load_experiment, record_run
from tests.helpers import PAPER

pytestmark = [pytest.mark.dart]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 0.5 s pinv run recorded in process: (RunRecord, file)."""
    experiment = dataclasses.replace(load_experiment(PAPER), duration=0.5)
    path = tmp_path_factory.mktemp("replay") / "pinv.mcap"
    return record_run(experiment, "pinv", path), path


def test_replay_in_the_recorded_mode_reproduces_the_torques(recorded):
    record, path = recorded
    result = replay(path)
    assert result.mode == "pinv" and result.frames == len(record.time)
    assert result.seq.tolist() == list(range(len(record.time)))
    np.testing.assert_allclose(result.torques, record.torques, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.recorded, record.torques, rtol=0, atol=0)
    np.testing.assert_allclose(result.slip, record.slip, rtol=0, atol=1e-9)
    assert result.max_torque_difference() <= 1e-9
    assert not result.rejected


def test_replay_in_another_mode_commands_other_torques(recorded):
    record, path = recorded
    result = replay(path, "qp")
    assert result.mode == "qp" and result.statuses.keys() <= {
        "optimal",
        "fallback_infeasible",
        "fallback_solver_error",
        "fallback_overrun",
    }
    assert result.max_torque_difference() > 1e-4  # the check above can fail
    np.testing.assert_allclose(result.slip, record.slip, rtol=0, atol=1e-9)  # same estimator


def test_replay_needs_the_config_attached_or_given(tmp_path, recorded):
    _, path = recorded
    source = read_recording(path)
    bare = tmp_path / "bare.mcap"
    with RecordingWriter(bare, "pcv-1", {"reference_clock": "seq", "mode": "pinv"}) as writer:
        for message in source.messages:
            writer.write_raw(
                message.suffix,
                message.kind,
                message.data,
                message.log_time,
                message.publish_time,
                message.sequence,
            )
    with pytest.raises(RecordingError, match="no experiment.toml, vehicle.toml attached"):
        replay(bare)
    result = replay(bare, config=PAPER)
    np.testing.assert_allclose(result.torques, result.recorded, rtol=0, atol=1e-9)


def test_pcv_replay_compares_modes_and_writes_them_beside_the_recorded(recorded, tmp_path, capsys):
    record, path = recorded
    out, summary = tmp_path / "replayed.mcap", tmp_path / "replay.json"
    assert (
        main(
            ["replay", str(path), "--compare", "pinv,qp", "--out", str(out), "--json", str(summary)]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "| pinv |" in printed and "| qp |" in printed
    modes = json.loads(summary.read_text())["modes"]
    assert modes["pinv"]["torque_difference_max_nm"] <= 1e-9
    assert modes["qp"]["torque_difference_max_nm"] > 1e-4
    assert len(modes["qp"]["torque_difference_rms_nm"]) == 8
    assert modes["qp"]["frames"] == len(record.time)
    written = read_recording(out)
    counts = written.counts()
    for mode in ("pinv", "qp"):
        assert (
            counts[f"replay/{mode}/torques"] == counts[f"replay/{mode}/state"] == len(record.time)
        )
    replayed = [m.value().torques for m in written.topic("replay/pinv/torques")]
    np.testing.assert_allclose(replayed, record.torques, rtol=0, atol=1e-9)
    assert written.topic("torques") == read_recording(path).topic("torques")  # copied as is
    assert written.metadata["pcv.replay.qp"]["mode"] == "qp"


def test_bad_replay_arguments_exit_2(recorded, capsys):
    _, path = recorded
    assert main(["replay", str(path), "--compare", "pinv,lqr"]) == 2
    assert "lqr" in capsys.readouterr().err
    assert main(["replay", str(path), "--mode", "qp", "--solver", "no-such-solver"]) == 2
    assert "no-such-solver" in capsys.readouterr().err
    assert main(["replay", str(path), "--out", str(path)]) == 2
    assert "overwrite" in capsys.readouterr().err


@pytest.mark.zenoh
@pytest.mark.slow
def test_replay_to_a_running_node_gets_the_recorded_torques_back(recorded, tmp_path):
    """``pcv replay FILE --to-node``: the recorded frames sent to a ``pcv serve`` in the
    recorded mode come back answered with the recorded torques (the node's reference
    runs on frame stamps, the in-process run on seq x period: round-off apart)."""
    from allocator.service.zenoh_config import endpoint, free_port
    from tests.helpers.service import Node, stopped_at_exit

    record, path = recorded
    where = endpoint(free_port())
    node = Node("replayed-1", "--listen", where, mode="pinv")
    out = tmp_path / "to-node.json"
    with stopped_at_exit(node):
        node.wait_for_log("allocator node replayed-1")
        assert (
            main(
                [
                    "replay",
                    str(path),
                    "--to-node",
                    "--vehicle",
                    "replayed-1",
                    "--connect",
                    where,
                    "--json",
                    str(out),
                    "--out",
                    str(tmp_path / "to-node.mcap"),
                ]
            )
            == 0
        )
        assert node.stop() == 0
    written = read_recording(tmp_path / "to-node.mcap").by_seq("replay/pinv/torques")
    assert sorted(written) == list(range(len(record.time)))
    np.testing.assert_allclose(
        np.array([written[k].torques for k in sorted(written)]), record.torques, rtol=0, atol=1e-6
    )  # each under its own frame
    summary = json.loads(out.read_text())["modes"]["pinv"]
    assert summary["frames"] == len(record.time)
    assert summary["torque_difference_max_nm"] <= 1e-6
    assert summary["rejected"] == {}
    assert f"{len(record.time)} frame(s) answered" in node.log


@pytest.mark.zenoh
def test_replay_to_a_node_that_is_not_there_fails_with_exit_code_3(recorded, capsys):
    from allocator.recording import replay_to_node as replay_client
    from allocator.service.zenoh_config import endpoint, free_port

    _, path = recorded
    start = replay_client.START_TIMEOUT
    replay_client.START_TIMEOUT = 1.0
    try:
        code = main(
            [
                "replay",
                str(path),
                "--to-node",
                "--vehicle",
                "nobody",
                "--listen",
                endpoint(free_port()),
            ]
        )
    finally:
        replay_client.START_TIMEOUT = start
    assert code == 3
    assert "no allocator node answers on pcv/nobody/health" in capsys.readouterr().err
