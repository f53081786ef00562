"""Publish any MAVLink link on Zenoh (the engine of ``mavguide bridge``).

Taps a pymavlink connection (plant_sim's ground-station link, a real autopilot,
a MAVProxy output) and publishes, for one vehicle, the same keys as the
guidance node: ``state`` (at each LOCAL_POSITION_NED), ``event`` (connected,
disconnected, armed, disarmed, mode, landed_state, landed, statustext) and
every raw frame under ``mavlink/<MESSAGE_NAME>``.  The bridge only listens: it
sends nothing on the link. With a signature check (``--signing-key``) it publishes
only frames signed with the key and fresh, so a forger on the link cannot write
into the telemetry.
"""
from __future__ import annotations

import threading
import time

from mavguide.mavlink.dialect import connect
from mavguide.mavlink.monitor import LinkMonitor
from mavguide.mavlink.signing import SignatureCheck
from mavguide.telemetry.publisher import TelemetryPublisher


def connect_mavlink(connection: str):
    """Open a pymavlink connection (MAVLink 2, the project's dialect).

    Raises
    ------
    ValueError
        pymavlink cannot open it.
    """
    try:
        return connect(connection, autoreconnect=True)
    except Exception as exc:  # serial, socket and parse errors alike
        raise ValueError(f"cannot open MAVLink connection {connection!r}: {exc}") from None


def run_bridge(conn, tm: TelemetryPublisher, monitor: LinkMonitor, stop: threading.Event,
               check: SignatureCheck | None = None) -> int:
    """Forward the link to ``tm`` until ``stop`` is set; return the frames forwarded.

    ``check``: publish only what it accepts (the others are counted in ``check.refused``)."""
    frames = 0
    while not stop.is_set():
        msg = conn.recv_match(blocking=True, timeout=0.2)
        wall = time.time()
        if msg is not None and check is not None and msg.get_type() != "BAD_DATA" and not check.accept(msg):
            msg = None
        if msg is not None and msg.get_type() != "BAD_DATA":
            tm.mavlink(msg.get_type(), msg.get_msgbuf())
            frames += 1
            outputs = monitor.update(msg, wall)
        else:
            outputs = []
        for topic, fields in outputs + monitor.check_timeout(wall):
            tm.publish_json(topic, fields)
    return frames
