"""Waiting on a running allocator node over an open Zenoh session: for it to answer
(its ``health`` queryable, :mod:`allocator.service.health`) and for the command answering a
frame. Used by the plant node, ``pcv drive``, the replay client, the fault-injection
link and the tests, so they all wait the same way.

A node that answers a query has seen the querying session's declarations made
before it (they travel ahead of the query), so once it answers it also knows where
to send its commands.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from typing import TYPE_CHECKING, Any

from allocator import wire
from allocator.errors import MessageError, NodeNotAnswering
from allocator.wire import MessageKind
from allocator.wire.keys import vehicle_keys

if TYPE_CHECKING:
    import zenoh

POLL_INTERVAL = 0.1  # [s] between two attempts


def ask_health(session: zenoh.Session, vehicle: str, timeout: float = 1.0) -> dict[str, Any] | None:
    """One health query to the node of ``vehicle``: its report, or None if none
    answered within ``timeout`` [s]."""
    for reply in session.get(vehicle_keys(vehicle).health, timeout=timeout):
        if reply.ok is not None:
            try:
                return json.loads(reply.ok.payload.to_bytes())
            except ValueError:  # another queryable on the key: not a node's report
                continue
    return None


def wait_for_node(
    session: zenoh.Session,
    vehicle: str,
    timeout: float = 30.0,
    publisher: zenoh.Publisher | None = None,
    stop: threading.Event | None = None,
    token: bool = False,
) -> dict[str, Any] | None:
    """Until the node of ``vehicle`` answers a health query (and, if given,
    ``publisher`` has a matching subscriber; with ``token``, its ``alive/allocator``
    liveliness token is seen); returns the report, or None if ``stop`` is set first.

    The one wait for an allocator node: the plant node, ``pcv drive``, the replay
    client and the tests use it. Health, not mode: a plant needs no right to change
    the mode (docs/security.md).

    Raises:
        NodeNotAnswering: not within ``timeout`` [s].
    """
    keys = vehicle_keys(vehicle)
    deadline = time.monotonic() + timeout
    while stop is None or not stop.is_set():
        # zenoh's stub types matching_status as bool; it is a MatchingStatus (.matching)
        matched = publisher is None or publisher.matching_status.matching  # type: ignore[attr-defined]
        if matched and (not token or _token_alive(session, keys.alive_allocator)):
            report = ask_health(session, vehicle, timeout=min(1.0, timeout))
            if report is not None:
                return report
        if time.monotonic() > deadline:
            raise NodeNotAnswering(
                f"no allocator node answers on {keys.health} within {timeout:g} s"
            )
        if stop is None:
            time.sleep(POLL_INTERVAL)
        else:
            stop.wait(POLL_INTERVAL)
    return None


def _token_alive(session: zenoh.Session, key: str) -> bool:
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=1.0))


def command_answering(
    commands: queue.Queue[bytes], seq: int, timeout: float
) -> tuple[wire.TorqueCommand | None, int]:
    """The :class:`~allocator.wire.codec.TorqueCommand` answering frame ``seq`` from a
    queue of command payloads, and how many other commands came before it; ``(None,
    others)`` after ``timeout`` [s]. Payloads that do not decode count as others."""
    deadline = time.monotonic() + timeout
    others = 0
    while (left := deadline - time.monotonic()) > 0:
        try:
            command = wire.decode(MessageKind.TORQUE_COMMAND, commands.get(timeout=left))
        except queue.Empty:
            break
        except MessageError:
            others += 1
            continue
        if command.frame_seq == seq:
            return command, others
        others += 1
    return None, others
