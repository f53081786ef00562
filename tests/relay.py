"""A scripted MAVLink relay between plant_sim and the node, for the link-fault tests.

Real sockets: the plant sends its offboard link to the relay's vehicle-side port,
the relay forwards each datagram to the node's port from its node-side socket, and
the node's answers go back to the plant. A ``fault(direction, datagram, msgs)``
callback decides per datagram: return a list of datagrams to deliver instead
(``[]`` drops it, ``[d, d]`` duplicates it, anything else replaces it). ``msgs`` are
the datagram's messages as pymavlink parses them (the fault may look, never build
bytes by hand). Faults of a whole direction (``blackout``) are plain flags.
"""
from __future__ import annotations

import select
import socket
import threading
import time

from mavguide.mavlink.dialect import mavlink

UP, DOWN = "up", "down"  # node -> vehicle, vehicle -> node


def _parse(data: bytes) -> list:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        return [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
    except Exception:
        return []


class Relay:
    """Forward between the plant (which sends to :attr:`vehicle_port`) and a node at ``node_port``."""

    def __init__(self, node_port: int, fault=None):
        self.node_addr = ("127.0.0.1", node_port)
        self.fault = fault or (lambda direction, data, msgs: [data])
        self.vehicle_side = self._socket()
        self.node_side = self._socket()
        self.vehicle_port = self.vehicle_side.getsockname()[1]
        self.plant_addr = None
        self.blackout = {UP: False, DOWN: False}
        self.counts = {UP: 0, DOWN: 0}
        self.start_wall = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _socket() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        return s

    def __enter__(self) -> Relay:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.vehicle_side.close()
        self.node_side.close()

    def inject(self, direction: str, data: bytes) -> None:
        """Deliver ``data`` as if it came through the link."""
        if direction == DOWN:
            self.node_side.sendto(data, self.node_addr)
        elif self.plant_addr is not None:
            self.vehicle_side.sendto(data, self.plant_addr)

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.vehicle_side, self.node_side], [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.vehicle_side:
                    self.plant_addr = addr
                    direction = DOWN
                else:
                    direction = UP
                self.counts[direction] += 1
                if self.blackout[direction]:
                    continue
                for out in self.fault(direction, data, _parse(data)):
                    self.inject(direction, out)
