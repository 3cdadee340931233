"""The one way to build a Zenoh session configuration: loopback only.

Every session of the service (nodes, tests, examples) is a peer that listens
and/or connects on ``tcp/127.0.0.1:<port>`` with multicast scouting and gossip
off, so nothing leaves the machine (``/work/shared/notes/zenoh.md``)::

    conf = loopback_config(listen=["tcp/127.0.0.1:7447"])
    conf = loopback_config(connect=["tcp/127.0.0.1:7447"])

``configs/zenoh/loopback.json5`` holds the same settings for tools that read a
file. An endpoint not on 127.0.0.0/8 over TCP raises :class:`ConfigError`.
"""

from __future__ import annotations

import ipaddress
import json
import socket
from collections.abc import Iterable

from .errors import ConfigError

LOOPBACK_NETWORK = ipaddress.ip_network("127.0.0.0/8")


def _error(message: str, value: object = None) -> ConfigError:
    return ConfigError("<zenoh>", "endpoint", message, value)


def check_endpoint(endpoint: str) -> str:
    """``endpoint`` if it is ``tcp/<address in 127.0.0.0/8>:<port>``.

    Raises:
        ConfigError: another protocol, a host name, a non-loopback address or a
            bad port.
    """
    if not isinstance(endpoint, str) or not endpoint.startswith("tcp/"):
        raise _error("must be tcp/127.x.y.z:PORT (loopback only)", endpoint)
    host, sep, port = endpoint[4:].rpartition(":")
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        address = None
    if not sep or address is None or address not in LOOPBACK_NETWORK:
        raise _error("address must be in 127.0.0.0/8 (loopback only)", endpoint)
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise _error("port must be 0..65535", endpoint)
    return endpoint


def loopback_settings(listen: Iterable[str] = (), connect: Iterable[str] = ()) -> dict:
    """The configuration as a dict (the keys set in the Zenoh config)."""
    listen = [check_endpoint(e) for e in listen]
    connect = [check_endpoint(e) for e in connect]
    if not listen and not connect:
        raise _error("give at least one listen or connect endpoint")
    return {
        "mode": "peer",
        "listen/endpoints": listen,
        "connect/endpoints": connect,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
    }


def loopback_config(listen: Iterable[str] = (), connect: Iterable[str] = ()):
    """A ``zenoh.Config``: peer, the given loopback endpoints only, no scouting.

    Raises:
        ConfigError: an endpoint not ``tcp/`` on 127.0.0.0/8, or no endpoint at all.
    """
    import zenoh

    conf = zenoh.Config()
    for key, value in loopback_settings(listen, connect).items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago (for tests and ``pcv compare``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def endpoint(port: int, host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>``, checked."""
    return check_endpoint(f"tcp/{host}:{port}")
