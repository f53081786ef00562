"""The project's UDP sockets for MAVLink: endpoints, binding, bounded reads.

Why not pymavlink's ``udpin``: it sets SO_REUSEADDR, so another process that sets it
too can bind the same port and take the datagrams. A socket bound here sets no such
option: while it is open the port is this process's alone, and a
second bind fails with "address in use".

A wait may poll before it sleeps (:func:`wait_readable`): in lockstep the answer to what a
process just sent comes within a millisecond or two, and a process that slept for it pays
the wake-up of an idle CPU (on a virtual machine a UDP round trip between two sleeping
processes costs 90 us, 28 us on one CPU). Polling gives the CPU to any other runnable task
between its looks (``sched_yield``), so it takes only what would have been idle.
"""
from __future__ import annotations

import os
import select
import socket
import time

__all__ = ["Address", "LinkError", "MAX_BURST", "POLL", "PromptPeer", "bind_udp", "parse_endpoint",
           "receive_datagrams", "wait_readable"]

Address = tuple[str, int]

MAX_DATAGRAM = 65535
MAX_BURST = 256  # datagrams read per call, so a flood cannot starve the caller
POLL = 0.002  # s a lockstep wait polls before it sleeps: covers most answers (a plan's step takes 1-1.5 ms)


class LinkError(Exception):
    """The endpoint cannot be used (bad URL, port in use)."""


def parse_endpoint(url: str) -> tuple[str, Address]:
    """``udpin:HOST:PORT`` (listen) or ``udpout:HOST:PORT`` (send there) -> (kind, address)."""
    kind, _, rest = url.partition(":")
    host, sep, port = rest.rpartition(":")
    if kind not in ("udpin", "udpout", "udp") or not sep or not host or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise LinkError(f"expected udpin:HOST:PORT or udpout:HOST:PORT, got {url!r}")
    try:
        info = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    except OSError:
        raise LinkError(f"cannot resolve host {host!r} in {url!r}") from None
    return ("udpin" if kind == "udp" else kind), (str(info[0][4][0]), int(port))


def bind_udp(addr: Address, url: str) -> socket.socket:
    """A non-blocking UDP socket bound to ``addr`` without SO_REUSEADDR.

    Raises
    ------
    LinkError
        The address cannot be bound (in use, not local); the message names ``url``.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise LinkError(f"cannot listen on {url}: {exc.strerror or exc}") from None
    sock.setblocking(False)
    return sock


class PromptPeer:
    """Whether a link's peer answers at once (lockstep): the poll of the next wait, :data:`POLL` while the
    first datagram after what was last sent came within it, else none (a peer on its own clock)."""

    def __init__(self) -> None:
        self._sent_at: float | None = None
        self.poll = 0.0

    def sent(self) -> None:
        self._sent_at = time.monotonic()

    def heard(self) -> None:
        if self._sent_at is not None:
            self.poll = POLL if time.monotonic() - self._sent_at <= POLL else 0.0
            self._sent_at = None


def wait_readable(socks: list[socket.socket], timeout: float, poll: float = 0.0) -> list[socket.socket]:
    """The sockets readable within ``timeout`` s: looked at until ``poll`` s have passed (yielding the
    CPU between looks), then waited on asleep for the rest."""
    timeout = max(timeout, 0.0)
    if poll > 0.0:
        start = time.monotonic()
        end = start + min(poll, timeout)
        while True:
            ready, _, _ = select.select(socks, [], [], 0.0)
            now = time.monotonic()
            if ready or now >= end:
                break
            os.sched_yield()
        if ready:
            return ready
        timeout -= now - start
    return select.select(socks, [], [], max(timeout, 0.0))[0]


def receive_datagrams(sock: socket.socket, timeout: float, poll: float = 0.0) -> list[tuple[bytes, Address]]:
    """The datagrams pending within ``timeout`` s (one wait, polled for its first ``poll`` s, then at
    most :data:`MAX_BURST`)."""
    ready = wait_readable([sock], timeout, poll)
    out: list[tuple[bytes, Address]] = []
    if not ready:
        return out
    for _ in range(MAX_BURST):
        try:
            data, addr = sock.recvfrom(MAX_DATAGRAM)
        except BlockingIOError:
            break
        except OSError:  # ICMP port unreachable from a previous send, etc.
            continue
        out.append((data, addr))
    return out
