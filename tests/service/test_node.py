"""The Zenoh service: loopback config, allocator node, plant node, lockstep over Zenoh.

Every session is loopback-only (allocator.service.zenoh_config) on free ports; every node
process is stopped with SIGINT and must exit cleanly.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import queue
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh

from allocator import wire
from allocator.control.reference import Gains
from allocator.errors import ConfigError
from allocator.service.zenoh_config import check_endpoint, endpoint, free_port, loopback_config
from allocator.wire.keys import vehicle_keys
from pcv_proto import pcv_pb2
from tests.helpers.service import PAPER, ROOT, nodes

TIMEOUT = 10.0  # [s] for any one expected message


# ---------------------------------------------------------------- helpers


class Client:
    """A test client session: collects torques and states of every vehicle."""

    def __init__(self, *connect: str):
        self.session = zenoh.open(loopback_config(connect=list(connect)))
        self.torques: queue.SimpleQueue = queue.SimpleQueue()
        self.states: queue.SimpleQueue = queue.SimpleQueue()
        self._declared = [
            self.session.declare_subscriber(
                "pcv/*/torques", lambda s: self.torques.put((str(s.key_expr), s.payload.to_bytes()))
            ),
            self.session.declare_subscriber(
                "pcv/*/state", lambda s: self.states.put((str(s.key_expr), s.payload.to_bytes()))
            ),
        ]
        self._publishers: dict[str, zenoh.Publisher] = {}

    def publisher(self, key: str):
        if key not in self._publishers:
            self._publishers[key] = self.session.declare_publisher(key)
        return self._publishers[key]

    def wait_for(self, vehicle: str) -> None:
        keys = vehicle_keys(vehicle)
        publisher = self.publisher(keys.encoders)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            alive = [
                r
                for r in self.session.liveliness().get(keys.alive_allocator, timeout=1.0)
                if r.ok is not None
            ]
            # the mode query travels after our subscriber declarations: once it is
            # answered, the node knows where to send its commands and states
            if (
                alive
                and publisher.matching_status.matching
                and self.mode(vehicle, wire.ModeRequest()).accepted
            ):
                return
            time.sleep(0.1)
        raise AssertionError(f"no allocator node for {vehicle}")

    def send(self, vehicle: str, payload: bytes) -> None:
        self.publisher(vehicle_keys(vehicle).encoders).put(payload)

    def next(self, channel: queue.SimpleQueue, kind: str, timeout: float = TIMEOUT):
        key, payload = channel.get(timeout=timeout)
        return key, wire.decode(kind, payload)

    def mode(self, vehicle: str, request: wire.ModeRequest) -> wire.ModeReply:
        replies = list(
            self.session.get(
                vehicle_keys(vehicle).mode,
                timeout=TIMEOUT,
                payload=wire.encode("mode_request", request),
            )
        )
        assert len(replies) == 1 and replies[0].ok is not None
        return wire.decode("mode_reply", replies[0].ok.payload.to_bytes())

    def close(self) -> None:
        for item in [*self._publishers.values(), *self._declared]:
            item.undeclare()
        self.session.close()


@contextlib.contextmanager
def client(*connect: str):
    c = Client(*connect)
    try:
        yield c
    finally:
        c.close()


def frame(vehicle: str, seq: int) -> bytes:
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    return wire.encode(
        "encoder_frame",
        wire.EncoderFrame(vehicle, seq, seq * 1e-3, np.zeros(8), np.zeros(8), flags),
    )


def answered_seq(c: Client, vehicle: str) -> int:
    key, command = c.next(c.torques, "torque_command")
    assert key == vehicle_keys(vehicle).torques and command.vehicle == vehicle
    return command.frame_seq


# ---------------------------------------------------------------- loopback config


def test_loopback_config_is_peer_on_loopback_without_scouting():
    conf = loopback_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.2:7448"])
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.2:7448"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    shipped = zenoh.Config.from_file(str(ROOT / "configs" / "zenoh" / "loopback.json5"))
    for key in ("mode", "scouting/multicast/enabled", "scouting/gossip/enabled"):
        assert shipped.get_json(key) == conf.get_json(key)
    for endpoints in json.loads(shipped.get_json("listen/endpoints")):
        check_endpoint(endpoints)


@pytest.mark.parametrize(
    "bad",
    [
        "tcp/0.0.0.0:7447",
        "tcp/192.168.1.2:7447",
        "tcp/[::]:7447",
        "tcp/localhost:7447",
        "udp/127.0.0.1:7447",
        "tcp/127.0.0.1",
        "tcp/127.0.0.1:70000",
        "127.0.0.1:7447",
    ],
)
def test_non_loopback_endpoints_are_refused(bad):
    with pytest.raises(ConfigError, match="endpoint"):
        loopback_config(listen=[bad])
    with pytest.raises(ConfigError, match="endpoint"):
        loopback_config(connect=[bad])


# ---------------------------------------------------------------- lockstep


@pytest.mark.dart
@pytest.mark.zenoh
@pytest.mark.slow
def test_lockstep_over_zenoh_equals_in_process_with_modes_in_parallel(tmp_path):
    from pcv_sim.experiment import load_experiment, run_mode

    out = tmp_path / "metrics.json"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "allocator.cli",
            "compare",
            PAPER,
            "--transport",
            "zenoh",
            "--modes",
            "pinv,qp",
            "--jobs",
            "2",
            "--duration",
            "1.0",
            "--json",
            str(out),
            "--out",
            str(tmp_path / "r"),
            "--quiet",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert result.returncode == 0, result.stderr
    assert "2 mode(s) at a time" in result.stdout
    payload = json.loads(out.read_text())
    assert payload["transport"] == "zenoh" and payload["duration_s"] == 1.0
    experiment = dataclasses.replace(load_experiment(PAPER), duration=1.0)
    for mode in ("pinv", "qp"):
        inproc = run_mode(experiment, mode).metrics()
        zenoh_run = payload["modes"][mode]
        assert abs(zenoh_run["mean_error_m"] - inproc["mean_error_m"]) <= 1e-6
        assert zenoh_run["max_error_m"] == pytest.approx(inproc["max_error_m"], abs=1e-6)
        assert zenoh_run["mean_abs_slip"] == pytest.approx(inproc["mean_abs_slip"], abs=1e-9)
        assert zenoh_run["torque_rms_nm"] == pytest.approx(inproc["torque_rms_nm"], abs=1e-9)
        assert zenoh_run["statuses"] == inproc["statuses"]


# ---------------------------------------------------------------- allocator node


@pytest.mark.zenoh
@pytest.mark.slow
def test_bad_payloads_are_rejected_and_counted_while_good_frames_are_answered():
    where = endpoint(free_port())
    with nodes(("veh-a", "--listen", where)) as (node,), client(where) as c:
        c.wait_for("veh-a")
        good = frame("veh-a", 0)
        wrong_version = pcv_pb2.EncoderFrame.FromString(good)
        wrong_version.schema_version = 2
        bad = [
            b"\xff\x00garbage\x13\x37",
            good[: len(good) // 2],
            b"",
            wrong_version.SerializeToString(),
            frame("veh-b", 5),
        ]
        c.send("veh-a", good)
        assert answered_seq(c, "veh-a") == 0
        for payload in bad:
            c.send("veh-a", payload)
            time.sleep(0.02)
        c.send("veh-a", frame("veh-a", 1))
        assert answered_seq(c, "veh-a") == 1
        c.send("veh-a", frame("veh-a", 2))
        assert answered_seq(c, "veh-a") == 2
        for payload in (frame("veh-a", 2), frame("veh-a", 1)):  # duplicate, stale
            c.send("veh-a", payload)
            time.sleep(0.02)
        c.send("veh-a", frame("veh-a", 3))
        assert answered_seq(c, "veh-a") == 3
        time.sleep(0.2)
        assert c.torques.empty()  # nothing answered the rejected payloads
        assert node.process.poll() is None  # still running
        health = subprocess.run(
            [
                sys.executable,
                "-m",
                "allocator.cli",
                "health",
                "--vehicle",
                "veh-a",
                "--connect",
                where,
                "--json",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert health.returncode == 0, health.stderr
        report = json.loads(health.stdout)
        assert report["node"] == "allocator" and report["answered"] == 4
        assert report["rejected_total"] == 7 and report["last_seq"] == 3
        assert report["counts"]["encoders: bad message"] == 4
        assert node.stop() == 0
    assert "4 frame(s) answered" in node.log
    summary = node.log.splitlines()[-1]
    for reason, count in (
        ("encoders: bad message", 4),
        ("encoders: another vehicle", 1),
        ("encoders: duplicate seq", 1),
        ("encoders: stale seq", 1),
    ):
        assert f"{reason}: {count}" in summary, node.log
    assert "schema_version: unsupported version 2" in node.log


@pytest.mark.zenoh
@pytest.mark.slow
def test_two_vehicles_on_one_network_do_not_see_each_others_commands():
    a, b = endpoint(free_port()), endpoint(free_port())
    with (
        nodes(("veh-a", "--listen", a), ("veh-b", "--listen", b, "--connect", a)),
        client(a, b) as c,
    ):
        c.wait_for("veh-a")
        c.wait_for("veh-b")
        for seq in range(3):
            c.send("veh-a", frame("veh-a", seq))
            assert answered_seq(c, "veh-a") == seq
        c.send("veh-b", frame("veh-b", 0))
        assert answered_seq(c, "veh-b") == 0  # b's first frame: a's frames did not reach b
        c.send("veh-b", frame("veh-b", 1))
        assert answered_seq(c, "veh-b") == 1
        time.sleep(0.2)
        assert c.torques.empty()


@pytest.mark.zenoh
@pytest.mark.slow
def test_mode_change_takes_effect_on_the_next_period_and_shows_in_the_state():
    where = endpoint(free_port())
    with nodes(("veh-a", "--listen", where)), client(where) as c:
        c.wait_for("veh-a")
        current = c.mode("veh-a", wire.ModeRequest())
        assert current.accepted and current.mode == "pinv" and current.solver == "daqp"
        c.send("veh-a", frame("veh-a", 0))
        _, batch = c.next(c.states, "allocator_states")  # a partial batch: no frame follows
        (state,) = batch.states
        assert state.frame_seq == 0 and state.mode == "pinv"
        c.next(c.torques, "torque_command")

        refused = c.mode("veh-a", wire.ModeRequest(mode="qp", solver="no-such-solver"))
        assert not refused.accepted and "no-such-solver" in refused.reason
        assert refused.mode == "pinv"  # all or nothing

        gains = Gains(kp=(9.0, 9.0, 1.0), kd=(3.0, 3.0, 2.0))
        reply = c.mode("veh-a", wire.ModeRequest(mode="qp", gains=gains))
        assert reply.accepted and reply.reason == "" and reply.mode == "qp"
        assert tuple(reply.gains.kp) == (9.0, 9.0, 1.0)
        c.send("veh-a", frame("veh-a", 1))
        _, command = c.next(c.torques, "torque_command")
        _, batch = c.next(c.states, "allocator_states")
        (state,) = batch.states
        assert command.frame_seq == 1 and command.mode == "qp"
        assert state.frame_seq == 1 and state.mode == "qp" and state.solver == "daqp"
