"""Faults of the running service (issue 4 and 5): the allocator killed and restarted
under the realtime plant, the plant restarted under a running allocator.

The plant node runs in this process (real DART, realtime clock) so the test can
read what its motor drivers do each period; the allocator is a ``pcv serve``
process. Every session is loopback-only on a free port. The assertions are on
simulated periods (the drivers' watchdog counts simulated time), not on wall-clock
timings, so a loaded machine makes the test slower, not flaky. The realtime plant's
watchdog is set to 0.2 s here (50 ms in the paper's file) so that a stall of the
allocator on the shared cores seldom trips it; when one does (the plant keeps the
wall-clock rate, the stalled allocator sends nothing), the trip is the watchdog doing
its job, so the test checks the rule period by period (a trip exactly when the
commands fell silent for the timeout) rather than that no stall happened.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
import zenoh

from allocator.service.waits import wait_for_node
from allocator.service.zenoh_config import endpoint, free_port, loopback_config
from pcv_sim.experiment import load_experiment
from pcv_sim.plant_node import PlantNode
from tests.helpers.service import PAPER, ROOT, Node, stopped_at_exit

pytestmark = [pytest.mark.dart, pytest.mark.zenoh, pytest.mark.slow]

WAIT = 60.0  # [s] bound on any one wait (against hangs, not a timing requirement)
WATCHDOG = 0.2  # [s] the realtime plant's command silence before torque is zeroed


class RealtimePlant:
    """A realtime plant node in a thread, logging per period: the frame seq the
    applied command answered (-1: none applied), the drivers' watchdog flag and
    their delivered motor torques."""

    def __init__(self, where: str, vehicle: str):
        experiment = load_experiment(PAPER)
        experiment = dataclasses.replace(
            experiment,
            motor_driver=dataclasses.replace(experiment.motor_driver, watchdog_timeout=WATCHDOG),
        )
        self.watchdog = experiment.motor_driver.watchdog_timeout  # [s]
        self.period = experiment.plant_config.control_period  # [s]
        self.applied: list[int] = []
        self.tripped: list[bool] = []
        self.torque: list[np.ndarray] = []
        self.speed: list[float] = []  # [m/s] true, of the chassis
        self.position: list[np.ndarray] = []  # [m] true (x, y) in W
        self.stop = threading.Event()
        self.session = zenoh.open(loopback_config(connect=[where]))
        self.node = PlantNode(self.session, experiment, vehicle)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None

    def _run(self) -> None:
        def on_step(_k, command, truth) -> None:
            driver = self.node.plant.driver
            self.applied.append(-1 if command is None else command.frame_seq)
            self.tripped.append(bool(self.node.plant.observe().flags.watchdog_tripped.any()))
            self.torque.append(driver.motor_torque.copy())
            self.speed.append(float(np.hypot(truth.twist[0], truth.twist[1])))
            self.position.append(truth.pose[:2].copy())

        try:
            self.node.run_realtime(10**7, self.stop, on_step)
        except BaseException as exc:  # reported by the test
            self.error = exc

    def wait(self, condition, what: str) -> None:
        deadline = time.monotonic() + WAIT
        while not condition():
            assert self.error is None, self.error
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            time.sleep(0.05)

    def commands_since(self, k: int) -> int:
        return sum(seq >= 0 for seq in self.applied[k:])

    def close(self) -> None:
        self.stop.set()
        self.thread.join(WAIT)
        self.node.close()
        self.session.close()


def test_killed_allocator_trips_the_watchdog_and_a_restarted_one_resumes_control():
    where = endpoint(free_port())
    first = Node("rt-a", "--listen", where)
    with stopped_at_exit(first):
        first.wait_for_log("allocator node rt-a")
        plant = RealtimePlant(where, "rt-a")
        try:
            plant.thread.start()
            # past the 2 s speed ramp: the vehicle moves at ~0.2 m/s
            plant.wait(lambda: plant.commands_since(0) >= 2500, "2500 commands applied")
            first.process.kill()  # SIGKILL: no goodbye, the token times out
            first.process.wait(WAIT)
            silence = round(plant.watchdog / plant.period)  # periods
            plant.wait(
                lambda: (
                    len(plant.applied)
                    > max(i for i, s in enumerate(plant.applied) if s >= 0) + 3 * silence
                ),
                "three watchdog silences without commands",
            )
            k_kill = len(plant.applied)
            second = Node("rt-a", "--listen", where)
            with stopped_at_exit(second):
                plant.wait(
                    lambda: plant.commands_since(k_kill) >= 3000,
                    "3000 commands from the restarted allocator",
                )
                second.wait_for_log("joined a running plant")
                plant.stop.set()
                plant.thread.join(WAIT)
        finally:
            plant.close()
    assert plant.error is None, plant.error

    applied = np.array(plant.applied)
    tripped = np.array(plant.tripped)
    torque = np.array(plant.torque)
    killed_at = max(i for i in range(k_kill) if applied[i] >= 0)  # last command of the first
    resumed_at = k_kill + int(np.argmax(applied[k_kill:] >= 0))  # first of the second
    assert resumed_at - killed_at > 3 * silence

    # the watchdog trips once the silence exceeds the configured timeout (the driver
    # compares the period's start with the last command's arrival), not later ...
    trip = killed_at + int(np.argmax(tripped[killed_at:]))
    assert tripped[trip] and trip - killed_at <= silence + 2, (trip, killed_at, silence)
    # ... not before, and from then on the reference is zero until a new command: the
    # delivered torque decays with the current loop (1 ms) to nothing
    assert trip - killed_at >= silence
    assert tripped[trip:resumed_at].all()
    # in every period, before the kill and after the restart too: tripped only after a
    # silence of the timeout, and always after a longer one. A loaded machine can stall
    # an allocator for the timeout (the plant keeps the wall-clock rate): that trip is
    # the watchdog doing its job, not a fault of the test; how often the allocator
    # misses its periods is measured by bench/bench_realtime.py, not asserted here.
    # (A silence of exactly the timeout trips in that period or the next: the driver
    # compares float stamps.)
    periods = np.arange(len(applied))
    # the period of the last command (the plant's reset arms the watchdog at period 0)
    last_command = np.maximum.accumulate(np.where(applied >= 0, periods, 0))
    silent = periods - last_command  # periods since then
    assert (silent[tripped] >= silence).all(), np.flatnonzero(tripped & (silent < silence))
    assert tripped[silent >= silence + 2].all(), np.flatnonzero(~tripped & (silent >= silence + 2))
    magnitude = np.abs(torque[trip:resumed_at]).max(axis=1)
    assert (np.diff(magnitude) <= 1e-12).all()
    assert magnitude[30:].max() <= 1e-6

    # no stale command is ever applied: each answers a frame newer than the last applied
    # and not newer than the one current (a command answering frame k applied at period >= k)
    seqs = applied[applied >= 0]
    assert (np.diff(seqs) > 0).all()
    periods = np.flatnonzero(applied >= 0)
    assert (seqs <= periods).all()
    assert seqs[seqs > killed_at].min() >= resumed_at - 5 * silence  # the new allocator's

    # the restarted allocator controls: its first command clears the watchdog (and so
    # does each one after a stall, by the rule above), and it holds the vehicle
    # where it was when it took over (it cannot know where the vehicle went while it
    # was away): at rest after 3 s, near that point, whatever speed it still had (how
    # long the restart took depends on the machine's load). How many periods get a
    # fresh command also depends on the load: bench/bench_realtime.py measures it.
    assert not tripped[resumed_at]
    speed, position = np.array(plant.speed), np.array(plant.position)
    assert speed[killed_at] > 0.1, speed[killed_at]  # m/s: it was moving
    assert speed[-200:].max() < 0.02, speed[-200:].max()  # m/s
    assert np.linalg.norm(position[-1] - position[resumed_at]) < 0.1  # m
    assert np.isfinite(torque).all()


def test_restarted_plant_is_noticed_and_the_allocator_starts_over():
    """Two lockstep runs of the same experiment against one allocator process: the
    allocator sees the first plant's token go, resets, and answers the second plant
    from frame 0 exactly as it answered the first (same seed: the same torques)."""
    from pcv_sim.plant_node import record_lockstep

    experiment = dataclasses.replace(load_experiment(PAPER), duration=0.3)
    where = endpoint(free_port())
    allocator = Node("restart-a", "--listen", where)
    with stopped_at_exit(allocator):
        allocator.wait_for_log("allocator node restart-a")
        first = record_lockstep(experiment, "pinv", loopback_config(connect=[where]), "restart-a")
        allocator.wait_for_log("plant: lost")
        second = record_lockstep(experiment, "pinv", loopback_config(connect=[where]), "restart-a")
        steps = round(0.3 / experiment.plant_config.control_period)
        _wait_until_answered(where, "restart-a", 2 * (steps + 1))  # the last frame too
        assert allocator.stop() == 0
    assert "plant restarted" in allocator.log
    assert first.torques.shape == second.torques.shape == (steps, 8)
    np.testing.assert_array_equal(second.torques, first.torques)
    np.testing.assert_array_equal(second.estimated, first.estimated)
    assert f"{2 * (steps + 1)} frame(s) answered" in allocator.log  # the last frame too
    assert "stale seq" not in allocator.log  # frame 0 of the second plant was accepted


def test_regression_one_forged_frame_to_an_idle_node_made_the_next_plant_fail_at_frame_0():
    """Issue 14: one forged frame (seq 3) sent to an idle node was answered; the real
    lockstep plant's frame 0 then looked like a restart held for confirmation, and
    the plant gave up waiting for its answer. The plant's first token starts the node
    over: the run is answered from frame 0, exactly as on a node that saw nothing."""
    from pcv_sim.plant_node import record_lockstep
    from tests.helpers.acl import frame

    experiment = dataclasses.replace(load_experiment(PAPER), duration=0.2)
    where = endpoint(free_port())
    allocator = Node("idle-a", "--listen", where)
    with stopped_at_exit(allocator):
        allocator.wait_for_log("allocator node idle-a")
        with zenoh.open(loopback_config(connect=[where])) as session:
            wait_for_node(session, "idle-a")
            session.put("pcv/idle-a/encoders", frame("idle-a", 3))
            _wait_until_answered(where, "idle-a", 1)  # the forged frame was taken
        run = record_lockstep(experiment, "pinv", loopback_config(connect=[where]), "idle-a")
        steps = round(0.2 / experiment.plant_config.control_period)
        _wait_until_answered(where, "idle-a", 1 + steps + 1)
        assert allocator.stop() == 0
    assert run.torques.shape == (steps, 8) and np.isfinite(run.torques).all()
    assert "the first plant declared its token" in allocator.log
    assert "restart held for confirmation" not in allocator.log


def test_link_faults_are_rejected_counted_and_every_accepted_frame_is_answered():
    """Frames dropped, duplicated and reordered on the link: the allocator answers
    each frame that arrives in order exactly once, rejects duplicates and older
    frames with the reason (its health counters say how many), commands only safe
    torques, and the vehicle keeps tracking."""
    from pcv_sim.fault_link import LinkFaults, run_faulty_link

    experiment = dataclasses.replace(load_experiment(PAPER), duration=2.0)
    steps = 2000
    where = endpoint(free_port())
    allocator = Node("link-a", "--listen", where)
    with stopped_at_exit(allocator), zenoh.open(loopback_config(connect=[where])) as session:
        allocator.wait_for_log("allocator node link-a")
        wait_for_node(session, "link-a")
        faulty = run_faulty_link(
            experiment,
            session,
            "link-a",
            LinkFaults(drop=0.05, duplicate=0.05, delay=0.05, seed=3),
            steps,
        )
    link, counts = faulty.link, faulty.health["counts"]
    assert min(link["dropped"], link["duplicated"], link["delayed"]) >= 50, link
    assert faulty.answered == link["sent"] + link["duplicated"]
    assert faulty.unexpected == 0
    # every duplicate and every late frame is rejected, whatever the reason: a duplicate
    # seq, stale (a copy that arrives after the next frame was answered), superseded, or
    # a late copy of frame 0, which looks like a restart and is held for confirmation
    # (issue 14: the sum once missed that category when frame 0 was the duplicated one)
    rejected = {reason: n for reason, n in counts.items() if reason.startswith("encoders: ")}
    assert sum(rejected.values()) == link["duplicated"] + link["delayed"], rejected
    assert set(rejected) <= {
        "encoders: duplicate seq",
        "encoders: stale seq",
        "encoders: superseded by a newer frame",
        "encoders: restart held for confirmation",
    }, rejected
    assert counts.get("encoders: duplicate seq", 0) <= link["duplicated"]
    assert faulty.health["answered"] == faulty.answered
    assert faulty.health["rejected_total"] == link["duplicated"] + link["delayed"]

    from allocator.model.vehicle import load_vehicle

    applied = faulty.torques[~np.isnan(faulty.torques[:, 0])]
    assert len(applied) == faulty.answered
    limit = load_vehicle(ROOT / "configs" / "vehicles" / "paper-4pcv.toml").torque_max
    assert np.isfinite(applied).all() and (np.abs(applied) <= limit + 1e-9).all()
    assert faulty.error.max() < 0.01  # m, over 2 s of the paper's trajectory


def _wait_until_answered(where: str, vehicle: str, frames: int) -> None:
    """Until the allocator's health says it answered ``frames`` frames (so a stop
    cannot race its last frame)."""
    from allocator.service.health import query_health

    deadline = time.monotonic() + WAIT
    while query_health(loopback_config(connect=[where]), vehicle)["answered"] < frames:
        assert time.monotonic() < deadline, f"{vehicle}: fewer than {frames} frames answered"
        time.sleep(0.1)
