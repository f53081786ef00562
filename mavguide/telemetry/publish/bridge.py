"""Publish any MAVLink link on Zenoh (the engine of ``mavguide bridge``).

Taps a MAVLink link (plant_sim's ground-station link, a real autopilot, a MAVProxy
output) and publishes, for one vehicle, the same keys as the guidance node:
``state`` (at each LOCAL_POSITION_NED), ``event`` (connected, disconnected, armed,
disarmed, mode, landed_state, landed, statustext) and every raw frame under
``mavlink/<MESSAGE_NAME>``.  The bridge only listens: it sends nothing on the link.
With a signature check (``--signing-key``) it publishes only frames signed with the
key and fresh, so a forger on the link cannot write into the telemetry.

A ``udpin:`` (or ``udp:``) link is the project's own socket (:mod:`mavguide.mavlink.udp`:
no SO_REUSEADDR, so no other process can share the port and take the datagrams),
read one datagram at a time (a datagram with anything malformed in it is dropped
whole). Every other connection string (serial, TCP, ``udpout:``) is pymavlink's.
"""
from __future__ import annotations

import threading
import time
from typing import Any

from mavguide.mavlink.datagram import DatagramParser
from mavguide.mavlink.dialect import connect
from mavguide.mavlink.monitor import LinkMonitor
from mavguide.mavlink.signing import SignatureCheck
from mavguide.mavlink.udp import LinkError, bind_udp, parse_endpoint, receive_datagrams
from mavguide.telemetry.publish.publisher import TelemetryPublisher

__all__ = ["DatagramTap", "PymavlinkTap", "connect_mavlink", "run_bridge"]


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
                out.extend(parsed.frames)  # another dialect's frames too: forwarded raw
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


#: A link the bridge reads: ``receive(timeout)`` the messages that arrive within it, ``malformed`` the
#: datagrams (or pymavlink's BAD_DATA) dropped, ``close()``.
Tap = DatagramTap | PymavlinkTap


def connect_mavlink(connection: str) -> Tap:
    """Open the link to tap (MAVLink 2, the project's dialect).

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


def run_bridge(tap: Tap, tm: TelemetryPublisher, monitor: LinkMonitor, stop: threading.Event,
               check: SignatureCheck | None = None) -> int:
    """Forward the link to ``tm`` until ``stop`` is set; return the frames forwarded.

    ``check``: publish only what it accepts (the others are counted in ``check.refused``)."""
    frames = 0
    while not stop.is_set():
        msgs = tap.receive(0.2)
        wall = time.time()
        for msg in msgs:
            if check is not None and not check.accept(msg):
                continue
            tm.mavlink(msg.get_type(), msg.get_msgbuf())
            frames += 1
            for topic, fields in monitor.update(msg, wall):
                tm.publish_json(topic, fields)
        for topic, fields in monitor.check_timeout(wall):
            tm.publish_json(topic, fields)
    return frames
