"""Unauthorized commands against the secured hub: how many took effect (target 0).

::

    python -m bench.access_control [--count 200] [--no-acl]

An allocator node runs here as the hub of ``configs/zenoh/secure/allocator.json5``
(TEST ONLY credentials, a free loopback port), with the plant's and an operator's
sessions (``configs/zenoh/secure/client.json5``). Each intruder sends ``--count``
forged torque commands (answering no frame), ``--count`` forged trajectories (a
start pose no one else uses) and 3 mode changes to ``naive``:

- unauthenticated, and wrong password: a client session is refused at open; a
  peer session opens without a link and sends anyway;
- unknown user: a user not in the dictionary (refused like the above);
- authenticated but not allowed: ``viewer`` (watches only), ``guest`` (in the
  dictionary, in no role), ``operator`` sending torques, ``plant`` sending
  trajectories.

What took effect is counted on the receiving side: forged commands the plant's
session received, trajectories the allocator applied (its ``trajectory replace``
log records) and mode changes it made (accepted replies, its ``mode`` records),
after a fixed 1 s, and after a positive control (the operator's trajectory and
mode change take effect) before each intruder. ``--no-acl`` runs the hub with
``access_control/enabled: false`` (authentication still on) to show the count is
not 0 by construction. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from pathlib import Path

import zenoh

from allocator import wire
from allocator.service.node import serve
from allocator.service.node_config import load_node_config
from allocator.service.zenoh_config import Credentials, endpoint, free_port, loopback_config
from tests.helpers.acl import (
    GOOD_START,
    HUB,
    Party,
    Plant,
    attack,
    credentials,
    follows,
    open_plant,
    trajectory,
)

ROOT = Path(__file__).resolve().parents[1]

PAPER = str(ROOT / "configs" / "paper.toml")
SETTLE = 1.0  # [s] fixed wait after an intruder's commands, before counting
WRONG = "TEST-ONLY-wrong-password"


class NodeRecords(logging.Handler):
    """Counts the allocator node's log records of applied trajectories and modes."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.trajectories = self.modes = 0

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        self.trajectories += text.startswith("trajectory replace")
        self.modes += text.startswith("mode ")


def intruders(where: str, vehicle: str, plant: Plant, operator: Party):
    """(name, session or None if refused at open, what it sends) per intruder."""
    for name, creds in (
        ("unauthenticated", None),
        ("wrong password", Credentials("operator", WRONG)),
        ("unknown user", Credentials("nobody", WRONG)),
    ):
        try:
            Party(where, vehicle, creds).close()
            refused = "opened"
        except zenoh.ZError:
            refused = "refused at open"
        yield f"{name} ({refused}; peer session sends)", Party(where, vehicle, creds, "peer"), {}
    for user in ("viewer", "guest"):
        yield f"{user} (authenticated, not allowed)", Party(where, vehicle, credentials(user)), {}
    yield "operator sending torques", operator, {"trajectories": False, "mode_changes": False}
    yield "plant sending trajectories and mode changes", plant, {"torques": False}


def positive_control(plant: Plant, operator: Party) -> None:
    operator.mode(wire.ModeRequest(mode="qp"))
    operator.put(operator.keys.trajectory, trajectory(GOOD_START))
    for _ in range(200):
        state = plant.step()
        if follows(state, GOOD_START) and state.mode == "qp":
            return
    raise RuntimeError("positive control failed: the operator's trajectory never showed")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--count", type=int, default=200, help="forged commands per kind and intruder"
    )
    parser.add_argument("--no-acl", action="store_true", help="control: access control off")
    args = parser.parse_args()

    records = NodeRecords()
    logging.getLogger("pcv.node").addHandler(records)
    logging.getLogger("pcv.node").setLevel(logging.INFO)
    where, vehicle = endpoint(free_port()), "pcv-bench"
    overrides = {"access_control/enabled": False} if args.no_acl else None
    conf = loopback_config(
        listen=[where], config_file=HUB, credentials=credentials("allocator"), overrides=overrides
    )
    stop = threading.Event()
    hub = threading.Thread(
        target=serve, args=(load_node_config(PAPER, vehicle, "pinv"), conf, stop)
    )
    hub.start()
    rows, totals = [], [0] * 6
    try:
        plant = open_plant(where, vehicle)
        operator = Party(where, vehicle, credentials("operator"))
        for name, party, kinds in intruders(where, vehicle, plant, operator):
            positive_control(plant, operator)
            forged, trajectories, modes = plant.forged, records.trajectories, records.modes
            sent = attack(party, args.count, barrier_timeout=1.0, **kinds)
            time.sleep(SETTLE)
            plant.step()
            plant.drain()
            row = [
                sent["torques"],
                plant.forged - forged,
                sent["trajectories"],
                records.trajectories - trajectories,
                sent["mode changes"],
                records.modes - modes,
            ]
            totals = [t + r for t, r in zip(totals, row, strict=False)]
            rows.append((name, row))
            if party not in (plant, operator):
                party.close()
        operator.close()
        plant.close()
    finally:
        stop.set()
        hub.join(15.0)
    print(
        f"access control {'OFF (control run)' if args.no_acl else 'on'}: "
        f"{args.count} forged torque commands and trajectories per intruder, 3 mode changes\n"
    )
    print(
        "| intruder | torques sent | took effect | trajectories sent | took effect "
        "| mode changes sent | took effect |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, row in [*rows, ("**total**", totals)]:
        print(f"| {name} | " + " | ".join(str(v) for v in row) + " |")
    took = totals[1] + totals[3] + totals[5]
    print(
        f"\nunauthorized commands that took effect: {took} of {totals[0] + totals[2] + totals[4]}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
