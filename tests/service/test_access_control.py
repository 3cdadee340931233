"""Access control and authentication of the Zenoh service (docs/security.md).

The allocator node is the hub (``configs/zenoh/secure/allocator.json5``: a router
that authenticates every connecting session by user/password and lets each
username send and receive only what its role needs); the plant, operator, viewer
and intruders connect to it. What took effect is read on the receiving side: the
commands the plant's session got, the allocator's states (desired pose, mode) and
its log. Every "no effect" is checked a fixed time after a positive control showed
the same path working, and a control run without access control shows the same
attacks do take effect there. Loopback only, free ports, TEST ONLY credentials.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time

import pytest
import zenoh

from allocator import wire
from allocator.errors import ConfigError
from allocator.service.zenoh_config import (
    Credentials,
    check_endpoint,
    endpoint,
    free_port,
    loopback_config,
)
from tests.helpers.acl import (
    CLIENT,
    FORGED_SEQ,
    FORGED_START,
    GOOD_START,
    HUB,
    TEST_CREDENTIALS,
    Party,
    Plant,
    attack,
    credentials,
    follows,
    frame,
    open_plant,
    trajectory,
)
from tests.helpers.service import PAPER, PcvProcess

SETTLE = 1.0  # [s] fixed wait after the attacks, before counting what took effect
ATTACKS = 20  # forged torque commands and trajectories per intruder


# ---------------------------------------------------------------- configuration


def _json(conf, key):
    return json.loads(conf.get_json(key))


def test_shipped_secure_configs_stay_on_loopback_and_carry_auth_and_acl():
    hub = loopback_config(config_file=HUB, credentials=credentials("allocator"))
    assert _json(hub, "mode") == "router"
    assert _json(hub, "access_control/enabled") is True
    assert _json(hub, "access_control/default_permission") == "deny"
    assert _json(hub, "transport/auth/usrpwd/dictionary_file") == str(TEST_CREDENTIALS / "users")
    client = loopback_config(
        connect=["tcp/127.0.0.1:7500"], config_file=CLIENT, credentials=credentials("plant")
    )
    assert _json(client, "mode") == "client" and _json(client, "listen/endpoints") == []
    assert _json(client, "connect/endpoints") == ["tcp/127.0.0.1:7500"]  # replaced the file's
    assert _json(client, "transport/auth/usrpwd/user") == "plant"
    for conf in (hub, client):
        for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
            assert _json(conf, key) is False
        for e in _json(conf, "listen/endpoints") + _json(conf, "connect/endpoints"):
            check_endpoint(e)
    for path in (HUB, CLIENT):  # no secret in the shipped files
        bare = zenoh.Config.from_file(str(path))
        assert _json(bare, "transport/auth/usrpwd") == {
            "user": None,
            "password": None,
            "dictionary_file": None,
        }


@pytest.mark.parametrize(
    "settings",
    [
        {"connect": ["tcp/192.168.1.2:7447"]},
        {"overrides": {"listen/endpoints": ["tcp/0.0.0.0:7447"]}},
        {"overrides": {"connect/endpoints": ["tls/127.0.0.1:7447"]}},
        {"overrides": {"scouting/multicast/enabled": True}},
        {"overrides": {"scouting/gossip/enabled": True}},
        {"overrides": {"listen/endpoints": [], "connect/endpoints": []}},
    ],
)
def test_secure_configs_refuse_anything_off_loopback(settings):
    with pytest.raises(ConfigError, match="endpoint|scouting"):
        loopback_config(config_file=HUB, **settings)


def test_bad_config_files_and_credentials_are_config_errors(tmp_path):
    gossip = tmp_path / "gossip.json5"
    gossip.write_text(
        '{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:7447"] }, '
        "scouting: { multicast: { enabled: false }, gossip: { enabled: true } } }"
    )
    with pytest.raises(ConfigError, match="gossip.json5: scouting/gossip/enabled"):
        loopback_config(config_file=gossip)
    (tmp_path / "users").write_text("# TEST ONLY\nplant:pw\n")
    cases = {
        "no-password.toml": ('user = "plant"\n', "password: user and password go together"),
        "colon.toml": ('user = "pl:ant"\npassword = "x"\n', "user: must be non-empty"),
        "comment.toml": ('dictionary_file = "users"\n', "line 1: must be user:password"),
        "typo.toml": ('usr = "plant"\n', "usr: unknown key"),
        "missing.toml": ('dictionary_file = "nope"\n', "dictionary_file: cannot read"),
    }
    for name, (text, message) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ConfigError, match=message):
            loopback_config(config_file=HUB, credentials=tmp_path / name)


# ---------------------------------------------------------------- sessions


@contextlib.contextmanager
def parties(where: str, vehicle: str):
    """The plant, an operator, a viewer and a guest (in the dictionary, in no role)."""
    opened = [open_plant(where, vehicle)]
    try:
        for user in ("operator", "viewer", "guest"):
            opened.append(Party(where, vehicle, credentials(user)))
        yield opened
    finally:
        for party in opened:
            party.close()


def _follow_operator(plant: Plant, operator: Party) -> wire.AllocatorState:
    """Positive control: the operator's mode change and trajectory take effect."""
    replies = operator.mode(wire.ModeRequest(mode="qp"))
    assert [r.accepted for r in replies] == [True] and replies[0].mode == "qp"
    operator.put(operator.keys.trajectory, trajectory(GOOD_START))
    for _ in range(200):  # frames until the trajectory shows (a bound, not a timing)
        state = plant.step()
        if follows(state, GOOD_START):
            assert state.mode == "qp"
            return state
    raise AssertionError("the operator's trajectory never showed in the states")


@pytest.mark.zenoh
def test_unauthenticated_and_unauthorized_sessions_have_no_effect():
    where, vehicle = endpoint(free_port()), "veh-acl"
    hub = PcvProcess(
        "-v",
        "serve",
        PAPER,
        "--vehicle",
        vehicle,
        "--mode",
        "pinv",
        "--zenoh-config",
        str(HUB),
        "--zenoh-credentials",
        str(TEST_CREDENTIALS / "allocator.toml"),
        "--listen",
        where,
    )
    try:
        with parties(where, vehicle) as (plant, operator, viewer, guest):
            _follow_operator(plant, operator)
            for _ in range(200):  # frames until the viewer's subscription has reached the hub
                if not viewer.states.empty():
                    break
                plant.step()
                time.sleep(0.01)
            viewer_states = viewer.states.qsize()
            assert viewer_states > 0 and guest.linked  # authenticated, links up

            # unauthenticated or wrong password: the hub refuses the link
            for creds in (None, Credentials("operator", "TEST-ONLY-wrong-password")):
                with pytest.raises(zenoh.ZError):
                    Party(where, vehicle, creds)
            intruders = [
                Party(where, vehicle, creds, mode="peer")
                for creds in (None, Credentials("operator", "TEST-ONLY-wrong-password"))
            ]
            try:
                assert not any(i.linked for i in intruders)
                # the barrier query waits long only for those allowed to ask
                sent = [attack(i, ATTACKS, barrier_timeout=1.0) for i in intruders]
                # authenticated but not allowed: viewer and guest anything, the
                # operator torques, the plant trajectories and mode changes
                sent += [
                    attack(viewer, ATTACKS),
                    attack(guest, ATTACKS, barrier_timeout=1.0),
                    attack(operator, ATTACKS, trajectories=False, mode_changes=False),
                    attack(plant, ATTACKS, torques=False),
                ]
                time.sleep(SETTLE)
            finally:
                for intruder in intruders:
                    intruder.close()

            # the hub answered the viewer's, the operator's and the plant's health query
            # after their forged puts: those were handled before the counting below
            assert [s["barrier"] for s in sent] == [False, False, True, False, True, True]
            assert sum(s["torques"] for s in sent) == 5 * ATTACKS
            assert sum(s["trajectories"] for s in sent) == 5 * ATTACKS
            assert sum(s["mode replies"] for s in sent) == 0  # no refused-but-answered either
            states = [plant.step() for _ in range(5)]
            plant.drain()
            assert plant.forged == 0 and plant.answers == plant.seq + 1
            assert all(follows(s, GOOD_START) and s.mode == "qp" for s in states)
            assert viewer.states.qsize() > viewer_states  # the viewer kept watching
            assert guest.states.empty()  # in no role: receives nothing from the hub either
            guest_torques = [guest.torques.get_nowait() for _ in range(guest.torques.qsize())]
            assert all(c.frame_seq >= FORGED_SEQ for c in guest_torques)  # its own puts only
        assert hub.stop() == 0
    finally:
        if hub.process.poll() is None:
            hub.stop()
    assert hub.log.count("trajectory replace") == 1, hub.log  # the operator's only
    assert "mode naive" not in hub.log


@pytest.mark.zenoh
def test_regression_a_burst_far_ahead_through_the_secured_hub_locked_the_plant_out():
    """Issue 14: with the plant's own credentials (the access control lets its frames
    through), 20 consecutive frames far ahead in seq with stamps 0.5 s ahead locked
    the running plant out for good. The frame rules reject them (a seq step must be
    its stamp step): every real frame after the burst is answered."""
    where, vehicle = endpoint(free_port()), "veh-lock"
    hub = PcvProcess(
        "-v",
        "serve",
        PAPER,
        "--vehicle",
        vehicle,
        "--zenoh-config",
        str(HUB),
        "--zenoh-credentials",
        str(TEST_CREDENTIALS / "allocator.toml"),
        "--listen",
        where,
    )
    try:
        plant = open_plant(where, vehicle)
        try:
            for _ in range(50):
                plant.step()
            stamp = plant.seq * 1e-3
            for k in range(20):
                forged = frame(vehicle, plant.seq + 10_000 + k, stamp + 0.5 + k * 1e-3)
                plant.put(plant.keys.encoders, forged)
            states = [plant.step() for _ in range(50)]  # each waits for its own answer
            assert [s.frame_seq for s in states] == list(range(50, 100))
            replies = plant.session.get(plant.keys.health, timeout=10.0)
            health = json.loads(next(r.ok for r in replies if r.ok).payload.to_string())
        finally:
            plant.close()
        counts = health["counts"]
        # each forged frame rejected by the stamp rule, or, when the burst arrived in one
        # wake-up of the loop, left over the input budget behind the plant's own frame
        rejected = counts.get("encoders: seq jump disagrees with its stamp jump", 0)
        assert rejected + counts.get("encoders: over the input budget", 0) == 20
        assert rejected > 0 and health["answered"] == 100
        assert hub.stop() == 0
    finally:
        if hub.process.poll() is None:
            hub.stop()


@pytest.mark.zenoh
def test_without_access_control_the_same_attacks_take_effect():
    """The control of the test above: the hub with ``access_control/enabled: false``
    (authentication still on) lets a viewer's forged commands through."""
    from allocator.service.node import serve
    from allocator.service.node_config import load_node_config

    where, vehicle = endpoint(free_port()), "veh-open"
    conf = loopback_config(
        listen=[where],
        config_file=HUB,
        credentials=credentials("allocator"),
        overrides={"access_control/enabled": False},
    )
    stop = threading.Event()
    hub = threading.Thread(
        target=serve, args=(load_node_config(PAPER, vehicle, "pinv"), conf, stop)
    )
    hub.start()
    try:
        with parties(where, vehicle) as (plant, operator, viewer, _):
            _follow_operator(plant, operator)
            sent = attack(viewer, ATTACKS, barrier_timeout=1.0)
            deadline = time.monotonic() + 10.0
            while plant.forged < ATTACKS and time.monotonic() < deadline:
                time.sleep(0.05)
                plant.drain()
            assert plant.forged == ATTACKS  # every forged command reached the plant
            assert sent["mode replies"] > 0
            assert any(follows(plant.step(), FORGED_START) for _ in range(50))
    finally:
        stop.set()
        hub.join(15.0)
    assert not hub.is_alive()
