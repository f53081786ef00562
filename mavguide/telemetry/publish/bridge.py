"""Publish any MAVLink link on Zenoh (the engine of ``mavguide bridge``).

Taps a MAVLink link (plant_sim's ground-station link, a real autopilot, a MAVProxy
output) and publishes, for one vehicle, the same keys as the guidance node:
``state`` (at each LOCAL_POSITION_NED), ``event`` (connected, disconnected, armed,
disarmed, mode, landed_state, landed, statustext) and every raw frame under
``mavlink/<MESSAGE_NAME>``.  The bridge only listens: it sends nothing on the link.
With a signature check (``--signing-key``) it publishes only frames signed with the
key and fresh, so a forger on the link cannot write into the telemetry.

The link is read by :func:`mavguide.mavlink.tap.open_tap` (``udpin:`` on a socket of our own,
datagram by datagram; anything else through pymavlink).
"""
from __future__ import annotations

import threading
import time

from mavguide.mavlink.monitor import LinkMonitor
from mavguide.mavlink.signing import SignatureCheck
from mavguide.mavlink.tap import Tap
from mavguide.telemetry.publish.publisher import TelemetryPublisher

__all__ = ["run_bridge"]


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
