"""The project's UDP sockets for MAVLink: endpoints, binding, bounded reads.

Why not pymavlink's ``udpin``: it sets SO_REUSEADDR, so another process that sets it
too can bind the same port and take the datagrams. A socket bound here sets no such
option: while it is open the port is this process's alone, and a
second bind fails with "address in use".
"""
from __future__ import annotations

import select
import socket

__all__ = ["Address", "LinkError", "MAX_BURST", "MAX_SEND", "bind_udp", "join_packets", "parse_endpoint",
           "receive_datagrams"]

Address = tuple[str, int]

MAX_DATAGRAM = 65535
MAX_BURST = 256  # datagrams read per call, so a flood cannot starve the caller
MAX_SEND = 1472  # bytes a datagram carries at most: an Ethernet frame's UDP payload (1500 - 20 - 8), never fragmented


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


def receive_datagrams(sock: socket.socket, timeout: float) -> list[tuple[bytes, Address]]:
    """The datagrams pending within ``timeout`` s (one wait, then at most :data:`MAX_BURST`)."""
    ready, _, _ = select.select([sock], [], [], max(timeout, 0.0))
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


def join_packets(packets: list[bytes]) -> list[bytes]:
    """Whole packets, in order, joined into datagrams of at most :data:`MAX_SEND` bytes."""
    out: list[bytes] = []
    run: list[bytes] = []
    size = 0
    for packet in packets:
        if run and size + len(packet) > MAX_SEND:
            out.append(b"".join(run))
            run, size = [], 0
        run.append(packet)
        size += len(packet)
    if run:
        out.append(b"".join(run))
    return out
