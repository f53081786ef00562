"""The Origin check in front of the live Foxglove server.

A web page open in a browser on this machine may open a WebSocket to any address the
browser reaches, loopback included: the browser sends the page's ``Origin`` header
and leaves the decision to the server. The Foxglove SDK's server (foxglove-sdk 0.30)
checks no Origin and offers no hook to, so :class:`OriginGate` listens where viewers
connect, reads each connection's HTTP upgrade request, and

- refuses (HTTP 403, then closes) a request whose ``Origin`` is not allowed;
- passes the others, bytes unchanged both ways, to the SDK's server;
- holds what viewers send while the server declares a channel (:attr:`OriginGate.held`).

The SDK's server (0.30) sends a new channel's advertisement to its viewers before it
records the channel for their subscriptions: a subscription that reaches it in between
is refused ("Unknown channel ID") and the viewer never gets that topic. A viewer
subscribes when it reads the advertisement, so its subscription, held at the gate until
the declaration has returned, always comes after the record.

Allowed: no ``Origin`` at all (a client that is not a browser: Foxglove desktop, a
script), a page served from this machine (``http(s)://localhost``, ``127.0.0.1`` or
``[::1]``, any port), and the origins given (``--allow-origin``, e.g.
``https://app.foxglove.dev``).

The SDK's server itself listens on an ephemeral loopback port and speaks TLS only,
with a certificate of a throwaway CA made at start that only the gate trusts: a page
that finds that port gets no plain WebSocket, and a browser refuses its certificate,
so the gate is the only way in.
"""
from __future__ import annotations

import asyncio
import socket
import ssl
import threading
from contextlib import nullcontext
from urllib.parse import urlsplit

__all__ = ["LOCAL_HOSTS", "OriginGate", "normalize_origin", "origin_allowed"]

LOCAL_HOSTS = ("localhost", "127.0.0.1", "::1")
MAX_HEAD = 16 * 1024  # bytes of an upgrade request at most
HEAD_TIMEOUT = 10.0  # s to send it
CHUNK = 64 * 1024  # bytes relayed per read
_REFUSAL = b"Origin not allowed\n"
FORBIDDEN = (b"HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain\r\nContent-Length: %d\r\n"
             b"Connection: close\r\n\r\n%s" % (len(_REFUSAL), _REFUSAL))
BAD_REQUEST = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"


def normalize_origin(text: str) -> str:
    """``scheme://host[:port]``, lower case, as a browser sends it.

    Raises
    ------
    ValueError
        Not an http(s) origin (a path, a user, no host).
    """
    value = text.strip().lower().rstrip("/")
    try:
        parts = urlsplit(value)
        parts.port  # noqa: B018 - raises ValueError on a bad port
    except ValueError:
        raise ValueError(f"not an origin (scheme://host[:port]): {text!r}") from None
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path or parts.query \
            or parts.fragment or "@" in parts.netloc:
        raise ValueError(f"not an origin (http(s)://host[:port]): {text!r}")
    return value


def origin_allowed(origin: str | None, allowed: frozenset[str]) -> bool:
    """Whether a request with this ``Origin`` header (None: none) may connect."""
    if origin is None:
        return True
    try:
        value = normalize_origin(origin)
    except ValueError:
        return False  # "null" (a file:// page, a sandboxed frame) and anything malformed
    return value in allowed or urlsplit(value).hostname in LOCAL_HOSTS


def _origins(head: bytes) -> list[str] | None:
    """The values of every Origin header of an HTTP request head; None if it is not one."""
    lines = head.decode("latin-1").split("\r\n")
    if len(lines[0].split(" ")) != 3:
        return None
    values = []
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep and name.strip().lower() == "origin":
            values.append(value.strip())
    return values


class OriginGate:
    """Listens on ``(host, port)`` and passes allowed upgrade requests to ``backend_port``
    on 127.0.0.1 over TLS (``backend_ca``: the CA that signed its certificate, PEM).

    ``start()`` binds (OSError if it cannot) and serves from a thread; ``stop()`` ends
    every connection. ``accepted`` and ``refused`` count the requests. While the lock
    ``held`` is held, nothing a viewer sends is passed on (the gate's thread waits: keep it short).
    """

    def __init__(self, host: str, port: int, backend_port: int, backend_ca: bytes, allowed: frozenset[str]):
        self.allowed = allowed
        self.accepted = 0
        self.refused = 0
        self._backend_port = backend_port
        self._tls = ssl.create_default_context(cadata=backend_ca.decode("ascii"))
        self._sock = socket.create_server((host, port))
        self.port: int = self._sock.getsockname()[1]
        self._loop = asyncio.new_event_loop()
        self._stopped = asyncio.Event()  # set in the loop's thread: the gate stops
        self.held = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="origin-gate", daemon=True)

    def start(self) -> OriginGate:
        # The server is made here, before the gate's thread runs the loop: a failure is the caller's.
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._handle, sock=self._sock, limit=MAX_HEAD))
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stopped.set)
            self._thread.join()
        self._sock.close()
        self._loop.close()

    def _run(self) -> None:
        self._loop.run_until_complete(self._serve())

    async def _serve(self) -> None:
        async with self._server:
            await self._stopped.wait()
        handlers = asyncio.all_tasks() - {asyncio.current_task()}  # the loop is the gate's own
        for task in handlers:
            task.cancel()
        await asyncio.gather(*handlers, return_exceptions=True)

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            await self._gate(reader, writer)
        except (OSError, ssl.SSLError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
            pass
        finally:
            writer.close()

    async def _gate(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT)
        origins = _origins(head)
        # A refusal is sent as the connection closes (_handle closes it; the transport flushes it first).
        if origins is None:
            writer.write(BAD_REQUEST)
            return
        if not all(origin_allowed(o, self.allowed) for o in origins):
            self.refused += 1
            writer.write(FORBIDDEN)
            return
        self.accepted += 1
        back_reader, back_writer = await asyncio.open_connection(
            "127.0.0.1", self._backend_port, ssl=self._tls, server_hostname="127.0.0.1")
        try:
            back_writer.write(head)
            await asyncio.gather(_pipe(reader, back_writer, self.held), _pipe(back_reader, writer))
        finally:
            back_writer.close()


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                hold: threading.Lock | None = None) -> None:
    """Copy until either end closes, then close ``writer`` (so the other pipe ends too); each write waits
    for ``hold`` if given."""
    try:
        while data := await reader.read(CHUNK):
            with hold or nullcontext():
                writer.write(data)
            await writer.drain()
    except (OSError, ssl.SSLError):
        pass
    finally:
        writer.close()
