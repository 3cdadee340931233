"""The one way to build a Zenoh session configuration (loopback only), and to open a
session on it (:func:`open_session`).

Every session of the service (nodes, tests, examples) listens and/or connects on
``tcp/127.0.0.1:<port>`` with multicast scouting and gossip off, so nothing
leaves the machine (``/work/shared/notes/zenoh.md``)::

    conf = loopback_config(listen=["tcp/127.0.0.1:7447"])
    conf = loopback_config(connect=["tcp/127.0.0.1:7447"])

A session can also start from a json5 file and carry user/password
authentication and an ``access_control`` block (docs/security.md)::

    conf = loopback_config(config_file="configs/zenoh/secure/allocator.json5",
                           credentials="/etc/pcv/allocator-credentials.toml")

``configs/zenoh/loopback.json5`` holds the plain settings for tools that read a
file. Whatever the source (defaults, file, arguments, overrides), the final
configuration is checked: an endpoint not on 127.0.0.0/8 over TCP, multicast
scouting or gossip on, another mode than peer/client/router, or plugins raise
:class:`ConfigError`.

Every session of the project is opened by :func:`open_session`, which turns Zenoh's
failure to connect or to listen into a :class:`~allocator.errors.SessionOpenError`
(one line naming the endpoints and the likely cause; exit code 3).
"""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import re
import socket
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from allocator.errors import ConfigError, SessionOpenError

if TYPE_CHECKING:
    import zenoh

    from allocator.config import Table

LOOPBACK_NETWORK = ipaddress.ip_network("127.0.0.0/8")
MODES = ("peer", "client", "router")
log = logging.getLogger("pcv.zenoh")
_TEST_ONLY_SEEN: set[str] = set()  # test credentials files already warned about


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


def loopback_config(
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    *,
    config_file: str | Path | None = None,
    credentials: str | Path | Credentials | None = None,
    overrides: Mapping[str, object] | None = None,
) -> zenoh.Config:
    """A ``zenoh.Config`` on the given loopback endpoints only, without scouting.

    Without ``config_file``: a peer on ``listen`` / ``connect``. With it: the json5
    file (e.g. ``configs/zenoh/secure/allocator.json5``: mode, endpoints,
    ``access_control``), its ``listen`` or ``connect`` endpoints replaced by the
    given ones when given. Then ``credentials`` (a :class:`Credentials` or the path
    of a credentials file, :func:`read_credentials`) sets
    ``transport/auth/usrpwd``, and ``overrides`` (``{"access_control/enabled":
    False}``, ...) are inserted as they are. The result is checked by
    :func:`check_loopback`.

    Raises:
        ConfigError: a bad file, credentials or override; an endpoint not ``tcp/``
            on 127.0.0.0/8, no endpoint at all, scouting or gossip on, another
            mode, plugins.
    """
    import zenoh

    listen, connect = list(listen), list(connect)
    if config_file is None:
        conf = zenoh.Config()
        settings = loopback_settings(listen, connect)
    else:
        conf = _from_file(config_file)
        settings = {}
        if listen:
            settings["listen/endpoints"] = [check_endpoint(e) for e in listen]
        if connect:
            settings["connect/endpoints"] = [check_endpoint(e) for e in connect]
    if credentials is not None:
        if not isinstance(credentials, Credentials):
            credentials = read_credentials(credentials)
        settings["transport/auth/usrpwd"] = credentials.usrpwd()
    settings.update(overrides or {})
    where = str(config_file) if config_file is not None else "<zenoh>"
    for key, value in settings.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:  # a key zenoh does not know, a value of the wrong type
            raise ConfigError(where, key, f"not accepted by zenoh: {exc}", value) from None
    check_loopback(conf, where)
    return conf


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(conf)``: the open session (a context manager, as zenoh's).

    Raises:
        SessionOpenError: Zenoh could not connect (nothing listens on the connect
            endpoints, or the hub refused the credentials: Zenoh does not say which)
            or could not listen (the port is taken); the message names the
            endpoints and the likely cause, without Zenoh's source locations.
    """
    import zenoh

    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise _open_error(conf, str(exc)) from None


_SOURCE_LOCATION = re.compile(r"\s*\bat /\S+\.rs:\d+\.?")  # " at /root/.cargo/.../x.rs:447."


def _open_error(conf: zenoh.Config, reason: str) -> SessionOpenError:
    """The :class:`SessionOpenError` for Zenoh's ``reason`` of not opening ``conf``."""
    reason = _SOURCE_LOCATION.sub("", reason).strip()
    listen, connect = (_endpoint_list(conf, f"{key}/endpoints") for key in ("listen", "connect"))
    if "Unable to connect" in reason and connect:
        if _get(conf, "transport/auth/usrpwd/user"):
            cause = (
                "nothing listens there (is the allocator hub running?), or it refused "
                "the user/password of --zenoh-credentials (docs/security.md)"
            )
        else:
            cause = (
                "nothing listens there (is `pcv serve` running?), or it is a secured hub "
                "that needs --zenoh-credentials (docs/security.md)"
            )
        return SessionOpenError(f"cannot connect to {', '.join(connect)}: {cause}", tuple(connect))
    if "listener" in reason and listen:
        cause = "the port is in use (another node on it?)" if "in use" in reason else reason
        return SessionOpenError(f"cannot listen on {', '.join(listen)}: {cause}", tuple(listen))
    endpoints = connect or listen
    return SessionOpenError(
        f"cannot open a Zenoh session on {', '.join(endpoints) or '-'}: {reason}", tuple(endpoints)
    )


def connect_endpoints(conf: zenoh.Config) -> list[str]:
    """The connect endpoints of ``conf`` (for messages naming where a client looked)."""
    return _endpoint_list(conf, "connect/endpoints")


def _endpoint_list(conf: zenoh.Config, key: str) -> list[str]:
    endpoints = _get(conf, key)
    if isinstance(endpoints, dict):  # per-mode lists: {router: [...], peer: [...]}
        endpoints = [e for v in endpoints.values() for e in (v or [])]
    return [e for e in endpoints or [] if isinstance(e, str)]


def _from_file(path: str | Path) -> zenoh.Config:
    import zenoh

    if not Path(path).is_file():
        raise ConfigError(str(path), "<file>", "no such file")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:  # not json5, or a key zenoh does not know
        raise ConfigError(str(path), "<file>", f"not a valid zenoh json5 config: {exc}") from None


def _get(conf: zenoh.Config, key: str) -> Any:
    import zenoh

    try:
        return json.loads(conf.get_json(key))
    except zenoh.ZError:  # a key this zenoh version does not have
        return None


def check_loopback(conf: zenoh.Config, where: str = "<zenoh>") -> None:
    """Raise unless ``conf`` (a ``zenoh.Config``) stays on the machine: mode peer,
    client or router; every listen and connect endpoint ``tcp/`` on 127.0.0.0/8 and
    at least one; multicast scouting and gossip off; no plugins loaded.

    Raises:
        ConfigError: naming ``where``, the key and the value.
    """
    mode = _get(conf, "mode")
    if mode not in MODES:
        raise ConfigError(where, "mode", f"must be one of {', '.join(MODES)}", mode)
    total = 0
    for key in ("listen/endpoints", "connect/endpoints"):
        endpoints = _get(conf, key)
        if isinstance(endpoints, dict):  # per-mode lists: {router: [...], peer: [...]}
            endpoints = [e for v in endpoints.values() for e in (v or [])]
        if not isinstance(endpoints, list):
            raise ConfigError(where, key, "must be a list of tcp/127.x.y.z:PORT", endpoints)
        for e in endpoints:
            try:
                check_endpoint(e)
            except ConfigError as exc:
                raise ConfigError(
                    where, key, "address must be tcp/ in 127.0.0.0/8 (loopback only)", e
                ) from exc
        total += len(endpoints)
    if not total:
        raise ConfigError(where, "listen/endpoints", "give at least one listen or connect endpoint")
    for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
        if _get(conf, key) is not False:
            raise ConfigError(where, key, "must be false (loopback only)", _get(conf, key))
    if _get(conf, "plugins_loading/enabled") or _get(conf, "plugins"):
        raise ConfigError(
            where, "plugins", "no plugins (they open their own sockets)", _get(conf, "plugins")
        )


@dataclass(frozen=True)
class Credentials:
    """A session's user/password authentication (``transport/auth/usrpwd``).

    Attributes:
        user, password: what this session presents when it connects (None on a
            session that only accepts connections).
        dictionary_file: ``user:password`` lines of the sessions this one accepts
            (None on a session that only connects). A session with credentials but
            no dictionary refuses every incoming link.
        test_only: the file says it holds published test credentials.
    """

    user: str | None = None
    password: str | None = None
    dictionary_file: Path | None = None
    test_only: bool = False

    def usrpwd(self) -> dict[str, str | None]:
        """The ``transport/auth/usrpwd`` block."""
        block: dict[str, str | None] = {}
        if self.user is not None:
            block.update(user=self.user, password=self.password)
        if self.dictionary_file is not None:
            block["dictionary_file"] = str(self.dictionary_file)
        return block


def read_credentials(path: str | Path) -> Credentials:
    """The credentials file (TOML, kept out of the repository, docs/security.md)::

        user = "plant"             # what this session presents when it connects
        password = "..."
        dictionary_file = "users"  # on a session that accepts connections:
                                   # user:password lines, relative to this file
        test_only = true           # published test credentials (tests only)

    Raises:
        ConfigError: the file is missing, not TOML, has an unknown key, a user
            without a password (or the reverse), a user or password with ``:`` or
            blanks, neither user nor dictionary, or a bad dictionary file.
    """
    from allocator.config import read_toml

    table = read_toml(path)
    table.reject_unknown({"user", "password", "dictionary_file", "test_only"})
    user, password, dictionary = (
        table.string(name) if name in table else None
        for name in ("user", "password", "dictionary_file")
    )
    if (user is None) != (password is None):
        raise table.error(
            "password" if user is not None else "user", "user and password go together"
        )
    for name, value in (("user", user), ("password", password)):
        if value is not None and (
            not value or ":" in value or value != value.strip() or "\n" in value
        ):
            raise table.error(
                name,
                "must be non-empty, without ':', newlines or edge blanks",
                "<hidden>" if name == "password" else value,
            )
    dictionary_file = None
    if dictionary is not None:
        dictionary_file = (Path(path).parent / dictionary).resolve()
        _check_dictionary(dictionary_file, table)
    if user is None and dictionary_file is None:
        raise table.error("user", "give user and password, dictionary_file, or both")
    test_only = table.boolean("test_only", False)
    if test_only and str(path) not in _TEST_ONLY_SEEN:
        _TEST_ONLY_SEEN.add(str(path))
        log.warning("%s: published test credentials (test_only = true): never on a vehicle", path)
    elif not test_only:
        for secret in (Path(path), dictionary_file):
            if secret is not None:
                _warn_if_readable(secret)
    return Credentials(user, password, dictionary_file, test_only)


def _check_dictionary(path: Path, table: Table) -> None:
    """Zenoh accepts only ``user:password`` lines (no comments); say which line is not."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise table.error("dictionary_file", f"cannot read: {exc.strerror}", str(path)) from None
    for number, line in enumerate(lines, 1):
        user, sep, password = line.partition(":")
        if line.strip() and (not sep or not user or not password or line.startswith("#")):
            raise table.error(
                "dictionary_file",
                f"line {number}: must be user:password "
                "(zenoh refuses the whole file otherwise; no comments)",
                str(path),
            )
    if not any(line.strip() for line in lines):
        raise table.error("dictionary_file", "no user:password line", str(path))


def _warn_if_readable(path: Path) -> None:
    """Log a warning when a file of secrets is readable by group or others."""
    if os.name == "posix" and path.stat().st_mode & 0o077:
        log.warning("%s holds secrets and is readable by group or others (chmod 600)", path)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago (for tests and ``pcv compare``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def endpoint(port: int, host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>``, checked."""
    return check_endpoint(f"tcp/{host}:{port}")
