"""Zenoh session configuration shared by every telemetry process.

The embedded default needs no configuration and stays on this machine: every
process is a peer that tries to listen on a fixed loopback *rendezvous* port and
also connects to it.  The first process to start owns the port; the others
connect to it, and gossip scouting then tells them about each other so they form
a full mesh of direct links (each also listens on an ephemeral loopback port).
When the owner exits, the others keep their direct links and retry the
rendezvous, so the next process to start owns it again.  Multicast scouting is
off: nothing is announced on the network.

A process that can neither own nor reach the rendezvous (another program, not a
Zenoh peer, holds the port) meets nobody, and nothing it publishes is logged: it says
so on stderr within :data:`RENDEZVOUS_WAIT` seconds of opening its session
(:func:`rendezvous_problem`), and a publisher waiting for loggers names that cause.

To span machines, pass a json5 file (``--zenoh-config``) or the ``--zenoh-mode`` /
``--zenoh-connect`` / ``--zenoh-listen`` shortcuts, typically ``--zenoh-mode client
--zenoh-connect tcp/ROUTER_HOST:7447`` with ``mavguide router`` (or zenohd) on the
router host.

A configuration whose TLS transport names private key files (``listen_private_key``,
``connect_private_key``; Zenoh reads them itself, relative to the working folder) is
refused unless each is a regular file readable by its owner only, as ssh requires of
its keys (:func:`mavguide.keyfiles.read_private`).
"""
from __future__ import annotations

import json
import logging
import re
import threading
import time
from dataclasses import dataclass, field

import psutil
import zenoh

from mavguide.defaults import ZENOH_RENDEZVOUS_PORT, ZENOH_ROUTER_PORT
from mavguide.keyfiles import KeyFileError, read_private

TLS_PRIVATE_KEYS = ("listen_private_key", "connect_private_key")
MAX_TLS_KEY = 64 * 1024  # bytes: a PEM private key is a few hundred
#: Seconds a session of the embedded default has to own or reach the rendezvous before it warns.
RENDEZVOUS_WAIT = 3.0
#: Where ``mavguide router`` listens unless told.
ROUTER_LISTEN = f"tcp/0.0.0.0:{ZENOH_ROUTER_PORT}"

log = logging.getLogger(__name__)


class ConfigError(ValueError):
    """A Zenoh configuration that cannot be used (bad file, key or endpoint)."""


def zenoh_error_text(exc: BaseException) -> str:
    """One readable line from a Zenoh error (drops the Rust source location)."""
    text = " ".join(str(exc).split())
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", text)


@dataclass
class ZenohSettings:
    """What the command line says about the Zenoh session.

    Attributes
    ----------
    config_file : str or None
        json5 Zenoh configuration file; the embedded default when None.
    mode : str or None
        ``peer``, ``client`` or ``router``; overrides the file.
    connect, listen : list of str
        Endpoints such as ``tcp/10.0.0.5:7447``; when given they replace the
        file's (or the default's) endpoints.
    """

    config_file: str | None = None
    mode: str | None = None
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)


def check_key_expr(key: str) -> None:
    """A :class:`ConfigError` saying why, unless ``key`` is a valid Zenoh key expression."""
    try:
        zenoh.KeyExpr(key)
    except zenoh.ZError as exc:
        raise ConfigError(f"invalid key expression {key!r}: {zenoh_error_text(exc)}") from None


def _insert(cfg: zenoh.Config, key: str, value: object) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config {key} = {json.dumps(value)}: {zenoh_error_text(exc)}") from None


def _config_dict(mode: str, listen: list[str], connect: list[str], *, gossip: bool, exit_on_failure: bool) -> dict:
    """A configuration dict without multicast scouting; ``exit_on_failure``: a listen endpoint that cannot
    be listened on fails the session's open (a connect endpoint never does: it is retried)."""
    return {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": gossip}},
        "listen": {"endpoints": listen, "exit_on_failure": exit_on_failure},
        "connect": {"endpoints": connect, "exit_on_failure": False},
    }


def default_config_dict(port: int = ZENOH_RENDEZVOUS_PORT) -> dict:
    """The embedded default as a dict: loopback peers meeting on ``tcp/127.0.0.1:port`` (the rendezvous).

    Gossip tells the peers met at the rendezvous about each other.  Only one process can own the
    rendezvous port; the others go on without it, each on an ephemeral port of its own.
    """
    rendezvous = f"tcp/127.0.0.1:{port}"
    return _config_dict("peer", [rendezvous, "tcp/127.0.0.1:0"], [rendezvous], gossip=True, exit_on_failure=False)


def isolated_config_dict(port: int, *, listen: bool, connect: bool, mode: str = "peer") -> dict:
    """A test configuration: no scouting at all, explicit loopback endpoints.

    Parameters
    ----------
    port : int
        The test's own port, ``tcp/127.0.0.1:port``.
    listen, connect : bool
        Listen on / connect to that endpoint.  A process that connects retries
        in the background until the listener exists, so start order is free.
    mode : str
        Zenoh mode.
    """
    endpoint = [f"tcp/127.0.0.1:{port}"]
    return _config_dict(mode, endpoint if listen else [], endpoint if connect else [], gossip=False,
                        exit_on_failure=True)


def router_config(settings: ZenohSettings) -> zenoh.Config:
    """The zenoh.Config of ``mavguide router``: the file's (its mode forced by ``settings``), or router
    mode listening on ``settings.listen`` (default :data:`ROUTER_LISTEN`), with gossip, without multicast.

    For telemetry across machines where zenohd is not installed: run it on one host, and start the
    other processes with ``--zenoh-mode client --zenoh-connect tcp/<that host>:7447``.
    ``--zenoh-connect tcp/127.0.0.1:7449`` also joins the local loopback peers of the embedded
    default (their rendezvous port) to the router's network.
    """
    if settings.config_file:
        return build_config(settings)
    return config_from_dict(_config_dict("router", settings.listen or [ROUTER_LISTEN], settings.connect,
                                         gossip=True, exit_on_failure=True))


def config_from_dict(values: dict) -> zenoh.Config:
    """A zenoh.Config from a (partial) configuration dict.

    Raises
    ------
    ConfigError
        Zenoh rejects a value.
    """
    try:
        return zenoh.Config.from_json5(json.dumps(values))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config: {zenoh_error_text(exc)}") from None


def default_config(port: int = ZENOH_RENDEZVOUS_PORT) -> zenoh.Config:
    """The embedded default (see the module docstring and :func:`default_config_dict`)."""
    return config_from_dict(default_config_dict(port))


def isolated_config(port: int, *, listen: bool, connect: bool, mode: str = "peer") -> zenoh.Config:
    """The zenoh.Config of :func:`isolated_config_dict`."""
    return config_from_dict(isolated_config_dict(port, listen=listen, connect=connect, mode=mode))


def build_config(settings: ZenohSettings) -> zenoh.Config:
    """The zenoh.Config for these settings.

    Raises
    ------
    ConfigError
        Unreadable or invalid file, unknown mode, malformed endpoint.
    """
    if settings.config_file:
        try:
            cfg = zenoh.Config.from_file(settings.config_file)
        except zenoh.ZError as exc:
            raise ConfigError(f"zenoh config file {settings.config_file}: {zenoh_error_text(exc)}") from None
    else:
        cfg = default_config()
    if settings.mode is not None:  # one of --zenoh-mode's choices (Zenoh refuses any other)
        _insert(cfg, "mode", settings.mode)
    if settings.listen:
        _insert(cfg, "listen/endpoints", settings.listen)
        # An explicit listen endpoint must work, or the user should hear of it.
        _insert(cfg, "listen/exit_on_failure", True)
    if settings.connect:
        _insert(cfg, "connect/endpoints", settings.connect)
    if not settings.config_file and not settings.listen and (settings.connect or settings.mode == "client"):
        # Joining a network elsewhere, or a client (which only connects, to the local rendezvous without
        # --zenoh-connect): do not also listen on the local rendezvous.
        _insert(cfg, "listen/endpoints", [])
    _check_tls_keys(cfg)
    return cfg


def _check_tls_keys(cfg: zenoh.Config) -> None:
    """ConfigError unless every TLS private key file the config names is private and regular."""
    for name in TLS_PRIVATE_KEYS:
        path = json.loads(cfg.get_json(f"transport/link/tls/{name}"))  # null when not set
        if isinstance(path, str):
            try:
                read_private(path, MAX_TLS_KEY)
            except KeyFileError as exc:
                raise ConfigError(f"zenoh TLS {name}: {exc}") from None


def open_session(cfg: zenoh.Config) -> zenoh.Session:
    """Open a session, turning Zenoh's error into a one-line :class:`ConfigError`.

    With a rendezvous (:func:`rendezvous_of`), a thread checks it once within
    :data:`RENDEZVOUS_WAIT` s and logs a warning if this session can neither own nor reach it.
    """
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise ConfigError(f"cannot open zenoh session: {zenoh_error_text(exc)}") from None
    endpoint = rendezvous_of(cfg)
    if endpoint is not None:
        threading.Thread(target=_watch_rendezvous, args=(session, endpoint), name="zenoh-rendezvous",
                         daemon=True).start()
    return session


def rendezvous_of(cfg: zenoh.Config) -> str | None:
    """The loopback endpoint a configuration both listens on and connects to (the embedded
    default's rendezvous), or None."""
    listen, connect = (json.loads(cfg.get_json(f"{kind}/endpoints")) for kind in ("listen", "connect"))
    if not isinstance(listen, list) or not isinstance(connect, list):  # endpoints per mode: not the default's
        return None
    both = [e for e in connect if e in listen and re.fullmatch(r"tcp/127\.0\.0\.1:[1-9]\d*", str(e))]
    return str(both[0]) if both else None


def rendezvous_problem(session: zenoh.Session, endpoint: str) -> str | None:
    """Why this session can neither own nor reach the rendezvous ``endpoint``, or None if it can
    (it holds the port, or has a link to some peer or router) or this cannot be told (the system's
    socket tables unreadable)."""
    try:
        if session.is_closed() or session.info.links():
            return None
    except zenoh.ZError:  # closing meanwhile
        return None
    port = int(endpoint.rsplit(":", 1)[1])
    try:
        if _listening(psutil.Process().net_connections("tcp"), port):
            return None  # this process holds it (its own sockets: cheap to read)
        if not _listening(psutil.net_connections("tcp"), port):
            return f"zenoh rendezvous {endpoint}: nothing listens there and this process could not: it meets no other"
    except psutil.Error:
        return None
    return (f"zenoh rendezvous {endpoint} is held by another program that is not a Zenoh peer: this process "
            f"meets no other, and nothing it publishes is logged")


def _watch_rendezvous(session: zenoh.Session, endpoint: str) -> None:
    deadline = time.monotonic() + RENDEZVOUS_WAIT
    while (problem := rendezvous_problem(session, endpoint)) is not None and time.monotonic() < deadline:
        time.sleep(0.1)
    if problem is not None and not session.is_closed():
        log.warning("warning: %s", problem)


def _listening(connections: list, port: int) -> bool:
    """Whether one of these TCP sockets listens on ``port`` of loopback (or of every address)."""
    return any(c.status == psutil.CONN_LISTEN and c.laddr.port == port and c.laddr.ip in _LOOPBACK_OR_ANY
               for c in connections)


_LOOPBACK_OR_ANY = ("127.0.0.1", "0.0.0.0", "::", "::1", "::ffff:127.0.0.1")
