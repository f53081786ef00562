"""Reading a MAVLink link without sending on it: :func:`open_tap`.

A ``udpin:`` (or ``udp:``) link is the project's own socket (:mod:`mavguide.mavlink.udp`:
no SO_REUSEADDR, so no other process can share the port and take the datagrams),
read one datagram at a time (a datagram with anything malformed in it is dropped
whole, :mod:`mavguide.mavlink.datagram`). Every other connection string (serial, TCP,
``udpout:``) is pymavlink's.
"""
from __future__ import annotations

from typing import Any

from mavguide.mavlink.datagram import DatagramParser
from mavguide.mavlink.dialect import connect
from mavguide.mavlink.udp import LinkError, bind_udp, parse_endpoint, receive_datagrams

__all__ = ["DatagramTap", "PymavlinkTap", "Tap", "open_tap"]


class DatagramTap:
    """A ``udpin`` link on our own socket, each datagram parsed on its own."""

    def __init__(self, url: str, addr: tuple[str, int]):
        self.sock = bind_udp(addr, url)
        self._parser = DatagramParser()
        self.malformed = 0  # datagrams dropped whole

    def receive(self, timeout: float) -> list[Any]:
        out: list[Any] = []
        for data, _ in receive_datagrams(self.sock, timeout):
            parsed = self._parser.parse(data)
            if parsed is None:
                self.malformed += 1
            else:
                out.extend(parsed.frames)  # another dialect's frames too (pymavlink's UNKNOWN_<id>)
        return out

    def close(self) -> None:
        self.sock.close()


class PymavlinkTap:
    """Any other pymavlink connection (serial, TCP, ``udpout``)."""

    def __init__(self, conn):
        self.conn = conn
        self.malformed = 0

    def receive(self, timeout: float) -> list[Any]:
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() == "BAD_DATA":
            self.malformed += 1
            return []
        return [] if msg is None else [msg]

    def close(self) -> None:
        self.conn.close()


#: A link read: ``receive(timeout)`` the messages that arrive within it, ``malformed`` the
#: datagrams (or pymavlink's BAD_DATA) dropped, ``close()``.
Tap = DatagramTap | PymavlinkTap


def open_tap(connection: str) -> Tap:
    """Open the link to read (MAVLink 2, the project's dialect).

    Raises
    ------
    ValueError
        It cannot be opened (bad string, port in use, no such device).
    """
    if connection.partition(":")[0] in ("udpin", "udp"):
        try:
            return DatagramTap(connection, parse_endpoint(connection)[1])
        except LinkError as exc:
            raise ValueError(str(exc)) from None
    try:
        return PymavlinkTap(connect(connection, autoreconnect=True))
    except Exception as exc:  # serial, socket and parse errors alike
        raise ValueError(f"cannot open MAVLink connection {connection!r}: {exc}") from None
