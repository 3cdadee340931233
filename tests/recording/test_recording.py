"""MCAP recordings (allocator/recording/): what a short in-process run writes, read
back with the mcap reader and the embedded schemas; truncated and killed files; the
generated Foxglove code; ``pcv plot``."""

import dataclasses
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from allocator import wire
from allocator.cli.main import main
from allocator.recording.reader import read_recording
from allocator.recording.writer import (
    EXPERIMENT_ATTACHMENT,
    METADATA_NAME,
    VEHICLE_ATTACHMENT,
    RecordingError,
    RecordingWriter,
)
from pcv_sim.experiment import load_experiment, record_run
from tests.helpers import PAPER, ROOT, protoc

DURATION = 0.4  # [s] simulated
WIRE = {
    "encoders": "pcv.v1.EncoderFrame",
    "torques": "pcv.v1.TorqueCommand",
    "state": "pcv.v1.AllocatorState",
    "truth": "pcv.v1.GroundTruth",
    "trajectory": "pcv.v1.Trajectory",
}
POSES = ("estimated_pose", "desired_pose", "truth_pose")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 0.4 s qp run recorded in process: (RunRecord, file, experiment)."""
    experiment = dataclasses.replace(load_experiment(PAPER), duration=DURATION)
    path = tmp_path_factory.mktemp("recording") / "run.mcap"
    return record_run(experiment, "qp", path), path, experiment


@pytest.mark.dart
def test_mcap_reader_finds_every_topic_with_schemas_that_decode(recorded):
    record, path, _ = recorded
    steps = len(record.time)
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {
            channel.topic: summary.schemas[channel.schema_id].name
            for channel in summary.channels.values()
        }
        assert topics == {
            **{f"pcv/pcv-1/{k}": v for k, v in WIRE.items()},
            **{f"pcv/pcv-1/foxglove/{k}": "foxglove.PoseInFrame" for k in POSES},
        }
        counts = {
            summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()
        }
        assert counts == {topic: 1 if topic.endswith("trajectory") else steps for topic in topics}
        last: dict[str, int] = {}
        decoded: dict[str, list] = {}
        for _, channel, message, proto in reader.iter_decoded_messages():
            assert message.log_time >= last.get(channel.topic, -1), channel.topic
            last[channel.topic] = message.log_time
            decoded.setdefault(channel.topic, []).append(proto)
    # the embedded schemas decode to the run's values; log times are the frame stamps
    torques = decoded["pcv/pcv-1/torques"]
    assert np.array_equal([list(m.torques) for m in torques], record.torques)
    assert [m.frame_seq for m in torques] == list(range(steps))
    states = decoded["pcv/pcv-1/state"]
    assert np.array_equal([list(m.slip) for m in states], record.slip)
    truths = decoded["pcv/pcv-1/truth"]
    assert np.array_equal(
        [[m.pose_in_world.x, m.pose_in_world.y] for m in truths], record.actual[:, :2]
    )
    assert last["pcv/pcv-1/torques"] == round(torques[-1].frame_stamp * 1e9)
    assert math.isclose(torques[-1].frame_stamp, record.time[-2], abs_tol=1e-12)


@pytest.mark.dart
def test_poses_for_the_3d_panel_are_the_estimated_desired_and_true_poses(recorded):
    record, path, _ = recorded
    recording = read_recording(path)
    poses = {name: recording.topic(f"foxglove/{name}") for name in POSES}
    k = len(record.time) // 2
    desired = recording.decode_with_schema(poses["desired_pose"][k + 1])  # frame k + 1
    truth = recording.decode_with_schema(poses["truth_pose"][k])  # truth after step k
    for pose, expected in ((desired, record.desired[k]), (truth, record.actual[k])):
        assert pose.frame_id == "world"
        assert math.isclose(pose.pose.position.x, expected[0], abs_tol=1e-12)
        assert math.isclose(pose.pose.position.y, expected[1], abs_tol=1e-12)
        q = pose.pose.orientation
        assert math.isclose(2 * math.atan2(q.z, q.w), expected[2], abs_tol=1e-9)
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)
    estimated = recording.decode_with_schema(poses["estimated_pose"][k])
    assert math.isclose(estimated.pose.position.x, record.estimated[k, 0], abs_tol=1e-12)
    assert (
        estimated.timestamp.seconds * 10**9 + estimated.timestamp.nanos
        == poses["estimated_pose"][k].log_time
    )


@pytest.mark.dart
def test_recording_carries_what_a_replay_needs(recorded):
    _, path, experiment = recorded
    recording = read_recording(path)
    assert recording.complete and not recording.truncated
    info = recording.metadata[METADATA_NAME]
    assert info["mode"] == "qp" and info["source"] == "inproc"
    assert float(info["control_period"]) == experiment.plant_config.control_period
    assert recording.attachments[EXPERIMENT_ATTACHMENT] == PAPER.read_bytes()
    assert (
        recording.attachments[VEHICLE_ATTACHMENT]
        == (ROOT / "configs" / "vehicles" / "paper-4pcv.toml").read_bytes()
    )
    [update] = recording.values("trajectory")
    assert update.action == "replace" and update.start_stamp == 0.0
    assert (
        update.apply(None).reference(1.234).pose.tolist()
        == experiment.trajectory.reference(1.234).pose.tolist()
    )


def _record_ends(data: bytes) -> list[tuple[int, int]]:
    """(end offset, opcode) of each record of an MCAP file, walked by hand."""
    ends, offset = [], 8  # after the magic
    while offset + 9 <= len(data) - 8:
        opcode, length = data[offset], int.from_bytes(data[offset + 1 : offset + 9], "little")
        offset += 9 + length
        ends.append((offset, opcode))
    return ends


@pytest.mark.dart
def test_a_file_cut_anywhere_reads_back_every_complete_message(recorded):
    _, path, _ = recorded
    data = path.read_bytes()
    full = read_recording(path).messages
    message_ends = [end for end, opcode in _record_ends(data) if opcode == 0x05]
    assert len(message_ends) == len(full)
    cut_file = path.with_name("cut.mcap")
    rng = np.random.default_rng(6)
    # cuts inside and at the end of the first records, then anywhere
    cuts = sorted({*range(8, 600, 7), *rng.integers(600, len(data) - 1, 60).tolist()})
    for cut in cuts:
        cut_file.write_bytes(data[:cut])
        recording = read_recording(cut_file)
        complete = sum(end <= cut for end in message_ends)
        assert recording.messages == full[:complete], cut
        assert not recording.complete
    # every message read from a cut file decodes
    cut_file.write_bytes(data[: len(data) // 2])
    for message in read_recording(cut_file).messages:
        if message.kind != "pose":
            message.value()


@pytest.mark.dart
def test_a_killed_recorder_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "allocator.cli",
            "run",
            str(PAPER),
            "--mode",
            "pinv",
            "--duration",
            "60",
            "--quiet",
            "--out",
            str(tmp_path / "out"),
            "--record",
            str(path),
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120  # a bound against hangs, not a timing requirement
        while not (path.exists() and path.stat().st_size > 300_000):
            assert process.poll() is None and time.monotonic() < deadline, "recorder did not write"
            time.sleep(0.05)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    recording = read_recording(path)
    assert not recording.complete
    assert recording.attachments.keys() == {EXPERIMENT_ATTACHMENT, VEHICLE_ATTACHMENT}
    frames = recording.values("encoders")
    commands = recording.values("torques")
    assert len(frames) > 100
    assert [f.seq for f in frames] == list(range(len(frames)))
    assert [c.frame_seq for c in commands] == list(range(len(commands)))
    assert len(frames) - len(commands) in (0, 1)


def test_not_an_mcap_file_is_a_recording_error(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(bad)
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "missing.mcap")
    assert main(["replay", str(bad)]) == 2


def test_compressed_recording_reads_back_the_same_messages(tmp_path):
    frame = wire.EncoderFrame(
        "pcv-1", 0, 0.0, np.zeros(8), np.zeros(8), wire.DriverFlags(*(np.zeros(8, bool),) * 3)
    )
    paths = []
    for compress in (False, True):
        paths.append(tmp_path / f"c{compress}.mcap")
        with RecordingWriter(paths[-1], "pcv-1", compress=compress) as writer:
            for seq in range(2000):
                writer.write_value(
                    "encoders", frame._replace(seq=seq, stamp=seq * 1e-3), seq * 1e-3, seq
                )
    plain, packed = (read_recording(p) for p in paths)
    assert plain.messages == packed.messages and len(plain.messages) == 2000
    assert paths[1].stat().st_size < paths[0].stat().st_size / 3


@pytest.mark.dart
@pytest.mark.slow
def test_pcv_plot_writes_the_figures(recorded, tmp_path, capsys):
    _, path, _ = recorded
    out = tmp_path / "figures"
    assert main(["plot", str(path), "--out", str(out)]) == 0
    for name in ("path.png", "slip.png", "error.png", "wheel_slip.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert "wheel_slip.png" in capsys.readouterr().out


def test_plot_of_a_recording_without_truth_names_what_is_missing(tmp_path, capsys):
    path = tmp_path / "no-truth.mcap"
    RecordingWriter(path, "pcv-1").close()
    assert main(["plot", str(path)]) == 2
    assert "no frame with both a state (0) and a truth (0)" in capsys.readouterr().err


def test_generated_foxglove_code_is_what_the_pinned_protoc_makes_of_the_proto(tmp_path):
    fresh_folder = protoc("pcv_proto/foxglove.proto", tmp_path)
    for name in ("foxglove_pb2.py", "foxglove_pb2.pyi"):
        assert (fresh_folder / name).read_text() == (ROOT / "pcv_proto" / name).read_text(), (
            f"pcv_proto/{name} differs from what grpcio-tools generates from "
            f"pcv_proto/foxglove.proto: "
            "regenerate it with the proto header's command"
        )


@pytest.mark.dart
@pytest.mark.zenoh
@pytest.mark.slow
def test_pcv_record_on_a_live_zenoh_session_records_a_replayable_run(tmp_path):
    from allocator.recording.replay import replay
    from allocator.service.zenoh_config import endpoint, free_port
    from tests.helpers.service import PcvProcess, stopped_at_exit

    path = tmp_path / "live.mcap"
    hub, allocator_port = endpoint(free_port()), endpoint(free_port())
    # peers do not forward: the recorder listens, and both nodes connect to it
    recorder = PcvProcess(
        "-v", "record", str(path), "--vehicle", "pcv-9", "--listen", hub, "--config", str(PAPER)
    )
    with stopped_at_exit(recorder):
        recorder.wait_for_log("recording pcv/pcv-9/**")
        serve = PcvProcess(
            "-v",
            "serve",
            str(PAPER),
            "--vehicle",
            "pcv-9",
            "--mode",
            "pinv",
            "--listen",
            allocator_port,
            "--connect",
            hub,
        )
        with stopped_at_exit(serve):
            plant = PcvProcess(
                "plant",
                str(PAPER),
                "--vehicle",
                "pcv-9",
                "--duration",
                "0.3",
                "--connect",
                allocator_port,
                "--connect",
                hub,
            )
            assert plant.wait(timeout=120) == 0, plant.log
        assert recorder.stop() == 0, recorder.log
    recording = read_recording(path)
    assert recording.complete and recording.info["source"] == "zenoh"
    counts = recording.counts()
    assert counts["encoders"] == counts["truth"] == 301, counts  # frame 0 and 300 steps
    assert counts["torques"] == counts["state"] == 301, counts  # the last frame is answered too
    assert counts["foxglove/estimated_pose"] == counts["foxglove/truth_pose"] == 301
    frames = recording.values("encoders")
    assert [f.seq for f in frames] == list(range(301))
    # one record per state, in order, whatever the node's state_batch (its messages hold 10)
    assert [s.frame_seq for s in recording.values("state")] == list(range(301))
    for suffix in ("encoders", "torques", "truth"):
        times = [m.log_time for m in recording.topic(suffix)]
        assert times == sorted(times) and times[-1] == round(frames[-1].stamp * 1e9)
    result = replay(recording)  # the node's settings, from the attached config
    assert result.mode == "pinv" and result.frames == 301
    np.testing.assert_allclose(result.torques, result.recorded, rtol=0, atol=1e-9)


@pytest.mark.zenoh
def test_the_live_recorder_skips_what_it_cannot_write_and_keeps_going(tmp_path):
    """A frame with a stamp beyond MAX_STAMP (valid protobuf, not an MCAP log time) is
    skipped and counted; the frames around it are written."""
    import zenoh

    from allocator.recording.live import ZenohRecorder
    from allocator.recording.writer import RecordingWriter
    from allocator.service.zenoh_config import endpoint, free_port, loopback_config

    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    good = [
        wire.encode(
            "encoder_frame",
            wire.EncoderFrame("pcv-1", seq, seq * 1e-3, np.zeros(8), np.zeros(8), flags),
        )
        for seq in (0, 2)
    ]
    huge = wire.to_message(
        "encoder_frame", wire.EncoderFrame("pcv-1", 1, 1e-3, np.zeros(8), np.zeros(8), flags)
    )
    huge.stamp = 1e300
    path = tmp_path / "live.mcap"
    with (
        zenoh.open(loopback_config(listen=[endpoint(free_port())])) as session,
        RecordingWriter(path, "pcv-1", {}) as writer,
    ):
        recorder = ZenohRecorder(session, writer)
        for payload in (good[0], huge.SerializeToString(), good[1]):
            recorder._write("pcv/pcv-1/encoders", payload, 0)  # as run() does per sample
        recorder.close()
    assert sum(recorder.skipped.values()) == 1, recorder.skipped
    frames = [m for m in read_recording(path).messages if m.suffix == "encoders"]
    assert [m.sequence for m in frames] == [0, 2]


def test_the_run_record_of_a_recording_is_the_run_it_recorded(recorded):
    """State k (the frame fed at step k) pairs with truth k (the truth after step k - 1)."""
    from allocator.evaluation.metrics import tracking_error
    from allocator.recording.reader import record_of_recording

    record, path, _ = recorded
    run = record_of_recording(read_recording(path))
    n = len(record.time)
    assert run.mode == "qp" and run.frames == n - 1 and run.has_truth and run.wall is None
    np.testing.assert_array_equal(run.estimated, record.estimated[1:])
    np.testing.assert_array_equal(run.slip, record.slip[1:])
    np.testing.assert_array_equal(run.torques, record.torques[1:])
    np.testing.assert_array_equal(run.solve_time, record.solve_time[1:])
    np.testing.assert_array_equal(run.actual, record.actual[:-1])
    np.testing.assert_array_equal(run.contact_slip, record.contact_slip[:-1])
    np.testing.assert_array_equal(run.error, tracking_error(run.desired, run.actual))
    assert sum(run.statuses.values()) == n - 1


def test_the_run_record_of_a_recording_without_truth(recorded, tmp_path):
    from allocator.recording.reader import record_of_recording

    record, path, _ = recorded
    source = read_recording(path)
    bare = tmp_path / "no-truth.mcap"
    with RecordingWriter(bare, "pcv-1", {"mode": "qp"}) as writer:
        for message in source.messages:
            if message.suffix != "truth":
                writer.write_raw(
                    message.suffix,
                    message.kind,
                    message.data,
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                )
    run = record_of_recording(read_recording(bare))
    assert not run.has_truth and run.error is None and run.frames == len(record.time)
    np.testing.assert_array_equal(run.torques, record.torques)
    assert run.metrics()["mean_error_m"] is None
    with pytest.raises(RecordingError, match=r"a state \(\d+\) and a truth \(0\)"):
        record_of_recording(read_recording(bare), require_truth=True)


def test_the_live_recorder_says_what_is_missing(caplog):
    """Issue 15: the documented live-record command recorded states but no encoder
    frame and no truth, silently. States without frames end the recording (exit 3);
    frames without truth, or nothing at all, are warned about once."""
    from collections import Counter

    from allocator.errors import NodeNotAnswering
    from allocator.recording.live import ArrivalCheck

    check = ArrivalCheck("pcv/x/", grace=3.0, quiet=10.0)
    start = check._start
    check(Counter(), start + 9.0)
    assert not caplog.records
    check(Counter(), start + 10.5)
    check(Counter(), start + 11.0)
    assert [r.getMessage() for r in caplog.records] == [
        "nothing on pcv/x/** after 10 s: are the nodes running, and does the recorder "
        "reach the plant and the allocator (docs/recording.md)?"
    ]
    states = Counter(state=5, torques=5)
    check(states, start + 12.0)  # the first message: the grace starts
    check(states, start + 14.9)
    with pytest.raises(NodeNotAnswering, match=r"no encoder frames on pcv/x/encoders \(state, "):
        check(states, start + 15.0)

    caplog.clear()
    check = ArrivalCheck("pcv/x/", grace=3.0)
    frames = Counter(encoders=3, state=3)
    check(frames, check._start + 1.0)
    check(frames, check._start + 4.5)
    check(frames, check._start + 5.0)
    assert [r.getMessage() for r in caplog.records] == [
        "no ground truth on pcv/x/truth: the recording has no true path "
        "(pcv plot needs it; a real vehicle publishes none)"
    ]
    check.final(frames)
    with pytest.raises(NodeNotAnswering, match="recorded: nothing"):
        ArrivalCheck("pcv/x/").final(Counter())
