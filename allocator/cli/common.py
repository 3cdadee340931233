"""What the ``pcv`` commands share: the loopback Zenoh session flags."""

from __future__ import annotations

import logging

log = logging.getLogger("pcv")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"



def session_config(args, default: str = "listen"):
    """The loopback-only Zenoh config of ``--listen`` / ``--connect``; with neither,
    ``default`` ("listen" or "connect") on :data:`DEFAULT_ENDPOINT`."""
    from allocator.service.zenoh_config import loopback_config

    listen, connect = args.listen or [], args.connect or []
    config_file = getattr(args, "zenoh_config", None)
    if not listen and not connect and config_file is None:
        (listen if default == "listen" else connect).append(DEFAULT_ENDPOINT)
    return loopback_config(listen, connect, config_file=config_file,
                           credentials=getattr(args, "zenoh_credentials", None))


def add_zenoh_arguments(p, vehicle: str | None = "pcv-1") -> None:
    p.add_argument("--vehicle", default=vehicle, help="vehicle id: keys under pcv/<vehicle>/"
                   + ("" if vehicle else " (default: the recorded one)"))
    p.add_argument("--listen", action="append", metavar="tcp/127.0.0.1:PORT",
                   help=f"listen endpoint, loopback only (default {DEFAULT_ENDPOINT} "
                   "unless --connect is given)")
    p.add_argument("--connect", action="append", metavar="tcp/127.0.0.1:PORT",
                   help="connect endpoint, loopback only")
    p.add_argument("--zenoh-config", metavar="FILE", help="start from this json5 session config "
                   "(e.g. configs/zenoh/secure/*.json5, docs/security.md); --listen/--connect "
                   "replace its endpoints")
    p.add_argument("--zenoh-credentials", metavar="FILE",
                   help="user/password authentication: a credentials file (docs/security.md)")

