"""The allocator node's input rules without the network (allocator/service/frame_rules.py):
which frames are answered, with which reference, and what is counted."""

import logging

import numpy as np
import pytest

from allocator import wire
from allocator.service.frame_rules import MAX_GAP, FrameHandler
from allocator.service.health import Health
from allocator.service.node_config import load_node_config
from tests.helpers import PAPER


@pytest.fixture
def handler():
    config = load_node_config(PAPER, "fh-1", "pinv")
    return FrameHandler(config, Health("allocator", "fh-1", logging.getLogger("test")))


def frame(seq: int, vehicle: str = "fh-1", stamp: float | None = None, rates=None):
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    return wire.EncoderFrame(
        vehicle,
        seq,
        seq * 1e-3 if stamp is None else stamp,
        np.zeros(8),
        np.zeros(8) if rates is None else rates,
        flags,
    )


def test_frames_in_order_are_answered_and_bad_ones_counted(handler):
    for seq in range(3):
        assert handler.frame(frame(seq)) is not None
    assert handler.frame(frame(2)) is None  # duplicate
    assert handler.frame(frame(1)) is None  # stale
    assert handler.frame(frame(3, stamp=0.0015)) is None  # stamp not increasing
    assert handler.frame(frame(3, vehicle="other")) is None
    assert handler.frame(frame(3)) is not None
    assert handler.last_seq == 3
    assert handler.health.rejected() == {
        "encoders: duplicate seq": 1,
        "encoders: stale seq": 1,
        "encoders: stamp not increasing": 1,
        "encoders: another vehicle": 1,
    }


def test_a_plant_restart_is_taken_when_its_token_or_its_next_frame_says_so(handler):
    for seq in range(5):
        handler.frame(frame(seq))
    handler.plant_lost()
    # a late duplicate or reordered frame of the lost plant: still stale, no reset
    assert handler.frame(frame(3, stamp=0.0031)) is None and handler.last_seq == 4
    # the token went: the new plant's frame 0 starts over at once
    assert handler.frame(frame(0)) is not None and handler.last_seq == 0
    assert handler.trajectory is handler.config.trajectory  # from stamp 0 again
    for seq in range(1, 5):
        handler.frame(frame(seq))
    # no word from the token (two plants' tokens overlapped): frame 0 is held ...
    assert handler.frame(frame(0)) is None and handler.last_seq == 4
    # ... and taken when frame 1 follows it
    assert handler.frame(frame(1)) is not None and handler.last_seq == 1
    handler.plant_lost()
    handler.plant_seen()  # a plant declared its token: start over at once
    assert handler.last_seq is None
    assert handler.frame(frame(0)) is not None
    assert handler.health.named_counts()["restart: plant restarted"] == 3
    assert handler.health.rejected() == {
        "encoders: stale seq": 1,
        "encoders: restart held for confirmation": 1,
    }


def test_joining_a_running_plant_holds_the_pose_once_the_next_frame_follows(handler):
    assert handler.frame(frame(2500)) is None  # the plant's clock: 2.5 s into its run
    out = handler.frame(frame(2501))
    assert out is not None and handler.trajectory is None
    assert handler.health.named_counts()["restart: joined a running plant"] == 1
    np.testing.assert_array_equal(out.control.pose_error, np.zeros(3))  # at rest, at the hold


def test_a_batch_started_plant_is_followed_not_held(handler):
    """A first frame just after the plant's start (its frame 0 superseded in a batch)
    follows the trajectory: the plant was not running before."""
    assert handler.frame(frame(1)) is not None
    assert handler.trajectory is handler.config.trajectory
    assert "restart: joined a running plant" not in handler.health.named_counts()


def test_frames_after_a_long_silence_are_answered_from_the_pose_estimate(handler):
    """A seq jump is held until the next frame follows it; after more than MAX_GAP the
    estimator starts over from its pose and integrates one period."""
    rates = handler.config.vehicle.jacobian(np.zeros(4)) @ np.array([0.2, 0.0, 0.0])
    for seq in range(50):
        handler.frame(frame(seq, rates=rates))
    pose = handler.controller.estimator.pose.copy()
    assert pose[0] > 0.005  # m: it moved
    gap = int(2 * MAX_GAP / handler.config.period)
    for late in (50 + gap, 50 + gap + 4_000_000):  # beyond the controller's 1 h dt limit too
        assert handler.frame(frame(late, rates=rates)) is None  # held
        out = handler.frame(frame(late + 1, rates=rates))  # follows
        assert out is not None and handler.last_seq == late + 1
        assert np.linalg.norm(out.pose[:2] - pose[:2]) < 1e-3  # one period, not the silence
        pose = out.pose
    assert handler.health.named_counts()["gap: estimator restarted after a silence"] == 2
    assert handler.health.named_counts()["encoders: jump held for confirmation"] == 2


@pytest.mark.parametrize(
    "glitch",
    [dict(seq=10 + 10**6), dict(seq=910), dict(seq=11, stamp=1e9), dict(seq=11, stamp=0.9)],
)
def test_a_single_frame_far_ahead_is_a_glitch_not_a_lockout(handler, glitch):
    """One decodable frame with a seq or stamp ahead of the last by more than JUMP (a
    glitch; 0.9 s is less than MAX_GAP but more than the drivers' watchdog) is held,
    then dropped when the next frames continue the old sequence; one whose stamp step
    is not its seq step (the last two) is rejected at once."""
    for seq in range(10):
        assert handler.frame(frame(seq)) is not None
    assert handler.frame(frame(glitch["seq"], stamp=glitch.get("stamp"))) is None
    for seq in range(10, 20):
        assert handler.frame(frame(seq)) is not None, seq
    assert handler.last_seq == 19
    counts = handler.health.named_counts()
    dropped = counts.get("glitch: a held frame not followed, dropped", 0)
    disagreeing = counts.get("encoders: seq jump disagrees with its stamp jump", 0)
    assert (dropped, disagreeing) == ((1, 0) if "stamp" not in glitch else (0, 1))


def _run(handler, seqs, offset: float = 0.0) -> list:
    """The frames of ``seqs`` (stamp seq * 1 ms + ``offset``) that were answered."""
    return [seq for seq in seqs if handler.frame(frame(seq, stamp=seq * 1e-3 + offset))]


@pytest.mark.parametrize("ahead", [10_000, 10**9])
def test_regression_a_burst_far_ahead_in_seq_with_stamps_half_a_second_ahead_locked_the_plant_out(
    handler, ahead
):
    """Issue 14: 20 consecutive frames far ahead in seq with stamps only 0.5 s ahead
    followed each other, so the second confirmed the first, and every real frame
    after them was stale. A seq step must be its stamp step (CLOCK_RATE_TOLERANCE):
    all 20 are rejected and the real plant goes on."""
    assert _run(handler, range(100)) == list(range(100))
    for k in range(20):
        forged = frame(99 + ahead + k, stamp=0.099 + 0.5 + k * 1e-3)
        assert handler.frame(forged) is None
    assert _run(handler, range(100, 200)) == list(range(100, 200))
    counts = handler.health.named_counts()
    assert counts["encoders: seq jump disagrees with its stamp jump"] == 20
    assert "restart: plant restarted" not in counts


def test_a_stamp_jump_without_its_seq_jump_is_rejected(handler):
    """The converse: one period in seq, 100 s in stamp (the real frames after it would
    all have a stamp not increasing)."""
    assert _run(handler, range(10)) == list(range(10))
    assert handler.frame(frame(10, stamp=100.0)) is None
    assert handler.frame(frame(11, stamp=100.001)) is None
    assert _run(handler, range(10, 20)) == list(range(10, 20))
    counts = handler.health.named_counts()
    assert counts["encoders: seq jump disagrees with its stamp jump"] == 2


@pytest.mark.parametrize("ahead", [0.5, 0.9, 10.0])
def test_a_burst_whose_seq_and_stamp_agree_holds_the_plant_off_for_at_most_its_jump(handler, ahead):
    """A burst that keeps seq and stamp together is taken (it is what a plant after a
    silence sends), but cannot lock the plant out: within MAX_GAP the real frames are
    answered again once they pass it; beyond MAX_GAP they go back more than a second
    and the node starts over with them (holding the vehicle, it joined a running
    plant)."""
    period = handler.config.period
    assert _run(handler, range(1500)) == list(range(1500))
    jump = round(ahead / period)
    for k in range(20):
        handler.frame(frame(1499 + jump + k))
    real = range(1500, 1500 + jump + 100)
    answered = _run(handler, real)
    assert answered[-1] == real[-1]
    assert answered == list(range(answered[0], real[-1] + 1))  # from then on, all
    if ahead < MAX_GAP:
        assert answered[0] == 1499 + jump + 20  # the first after the burst's last
    else:
        assert answered[0] == 1501  # frame 1500 held as a restart, 1501 confirmed it
        assert handler.health.named_counts()["restart: joined a running plant"] == 1


def test_regression_one_forged_frame_to_an_idle_node_made_the_next_plant_fail_at_frame_0(
    handler,
):
    """Issue 14: a forged frame (seq 3) to an idle node was taken; the real plant's
    frame 0 then went back as a restart, held for confirmation, and a lockstep plant
    waits for frame 0's answer. A first plant token starts the node over."""
    assert handler.frame(frame(3)) is not None
    handler.plant_seen()  # the real plant declares its token, then runs from frame 0
    assert _run(handler, range(5)) == list(range(5))
    assert handler.trajectory is handler.config.trajectory
    assert handler.health.named_counts()["restart: plant restarted"] == 1
    handler.plant_seen()  # a token event again, without a loss: no restart
    assert _run(handler, range(5, 10)) == list(range(5, 10))
    assert handler.health.named_counts()["restart: plant restarted"] == 1


def test_a_first_token_before_any_frame_changes_nothing(handler):
    handler.plant_seen()  # no frame yet: nothing to clear
    assert "restart: plant restarted" not in handler.health.named_counts()
    assert _run(handler, range(3)) == list(range(3))


def test_a_first_frame_far_ahead_does_not_lock_the_node_out(handler):
    assert handler.frame(frame(10**9)) is None
    for seq in range(5):
        assert handler.frame(frame(seq)) is not None, seq
    assert handler.health.named_counts()["glitch: a held frame not followed, dropped"] == 1


def test_a_refused_frame_changes_nothing(handler):
    """A frame the controller refuses (non-finite rates pass the message checks only
    when built in code) leaves the trajectory's time base and the last seq alone."""
    handler.trajectory_start = None  # a replace without a start stamp is pending
    bad = frame(3, rates=np.full(8, 1e9))  # beyond the controller's joint-rate limit
    assert handler.frame(bad) is None
    assert handler.trajectory_start is None and handler.last_seq is None
    assert "restart: joined a running plant" not in handler.health.named_counts()
    assert handler.health.rejected() == {"encoders: controller refused the frame": 1}


@pytest.mark.parametrize(
    ("start", "reason"),
    [
        ((50.0, 0.0, 0.0), "50 m from the pose estimate"),
        ((1e300, 0.0, 0.0), "1e+300 m from the pose estimate"),
        ((0.5, 0.5, 1.6), "start heading 91.7 deg"),
    ],
)
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # 1e300^2 checked
def test_regression_a_trajectory_starting_50_m_away_drove_the_vehicle_there(
    handler, start, reason, caplog
):
    """Issue 14: a trajectory that passed every check but started 50 m (or 1e300 m)
    away drove the vehicle at 2.61 m/s for over 10 s. A replace must start within
    ``[service] max_start_distance`` (2 m) and ``max_start_heading_deg`` (45 deg) of
    the pose estimate; an append continues the trajectory in effect."""
    from allocator.control.trajectory import Line, Trajectory

    assert _run(handler, range(10)) == list(range(10))
    line = [Line(duration=2.0, speed=0.1, direction=0.0, ramp=1.0)]
    far = wire.TrajectoryUpdate.from_trajectory(Trajectory(line, start))
    before = handler.trajectory
    assert handler.trajectory_update(far) is False and handler.trajectory is before
    counts = handler.health.named_counts()
    # the one counter that depends on the machine's load: each step's compute is timed on
    # the wall clock, and a step preempted on a loaded machine is over the 1 ms period;
    # every other counter is exact (nothing else was counted)
    counts.pop("deadline: compute over the period", None)
    assert counts == {"trajectory: start too far from the pose estimate": 1}
    assert reason in caplog.text
    near = wire.TrajectoryUpdate.from_trajectory(Trajectory(line, (1.2, -1.5, -0.7)))
    assert handler.trajectory_update(near) is True
    append = wire.TrajectoryUpdate(wire.TrajectoryAction.APPEND, tuple(line))
    assert handler.trajectory_update(append) is True
    assert handler.trajectory.duration == 4.0


def test_the_start_distance_is_configured_in_the_service_table(tmp_path):
    from allocator.errors import ConfigError
    from allocator.service.node_config import MAX_START_DISTANCE

    text = PAPER.read_text().replace('"vehicles/', f'"{PAPER.parent}/vehicles/')
    path = tmp_path / "exp.toml"
    path.write_text(text + "\n[service]\nmax_start_distance = 0.5\nmax_start_heading_deg = 10.0\n")
    config = load_node_config(path, "fh-1", "pinv")
    assert config.max_start_distance == 0.5 and config.max_start_heading == pytest.approx(
        0.1745, abs=1e-4
    )
    for bad in ("max_start_distance = 0.0", f"max_start_distance = {2 * MAX_START_DISTANCE}"):
        path.write_text(text + f"\n[service]\n{bad}\n")
        with pytest.raises(ConfigError, match="service.max_start_distance: must be"):
            load_node_config(path, "fh-1", "pinv")
