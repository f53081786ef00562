"""Publish any MAVLink link on Zenoh (the engine of ``mavguide bridge``).

Taps a pymavlink connection (plant_sim's ground-station link, a real autopilot,
a MAVProxy output) and publishes, for one vehicle, the same keys as the
guidance node: ``state`` (at each LOCAL_POSITION_NED), ``event`` (connected,
disconnected, armed, disarmed, mode, landed_state, landed, statustext) and
every raw frame under ``mavlink/<MESSAGE_NAME>``.  The bridge only listens: it
sends nothing on the link.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

from mavguide.model.frames import ned_to_enu
from mavguide.mavlink.vocabulary import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, is_autopilot_heartbeat
from mavguide.telemetry.publisher import TelemetryPublisher

LANDED_STATES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
# PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31 (DESIGN.md section 4).
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      8: "FOLLOW_TARGET", 9: "PRECLAND"}


def mode_name(base_mode: int, custom_mode: int) -> str:
    """A readable mode name from a HEARTBEAT, PX4-style (``OFFBOARD``, ``AUTO.LOITER``)."""
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"BASE_{base_mode}"
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main)
    if name is None:
        return f"CUSTOM_{custom_mode}"
    if main == 4 and sub:
        return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, sub)}"
    return name


@dataclass
class LinkMonitor:
    """Vehicle state and events from the messages of one link (no I/O).

    Parameters
    ----------
    sysid : int
        The vehicle followed; 0 follows the first system whose HEARTBEAT is
        neither a ground station nor an invalid autopilot.
    heartbeat_timeout : float
        Seconds without a HEARTBEAT from the vehicle before ``disconnected``.
    source : str
        The ``source`` field of the states published (``bridge`` or ``node``).
    """

    sysid: int = 0
    heartbeat_timeout: float = 3.0
    source: str = "bridge"
    connected: bool = False
    armed: bool | None = None
    mode: str | None = None
    landed_state: str | None = None
    t: float | None = None
    last_heartbeat: float = field(default=0.0, repr=False)

    def update(self, msg, wall: float) -> list[tuple[str, dict]]:
        """The ``(topic, fields)`` to publish for one received message."""
        kind = msg.get_type()
        if self.sysid == 0 and is_autopilot_heartbeat(msg):
            self.sysid = msg.get_srcSystem()
        if self.sysid == 0 or msg.get_srcSystem() != self.sysid:
            return []
        handler = {"HEARTBEAT": self._heartbeat, "LOCAL_POSITION_NED": self._position,
                   "EXTENDED_SYS_STATE": self._sys_state, "STATUSTEXT": self._statustext}.get(kind)
        return handler(msg, wall) if handler else []

    def check_timeout(self, wall: float) -> list[tuple[str, dict]]:
        """A ``disconnected`` event once the heartbeats have stopped."""
        if self.connected and wall - self.last_heartbeat > self.heartbeat_timeout:
            self.connected = False
            return [self._event("disconnected", silent_s=round(wall - self.last_heartbeat, 3))]
        return []

    def _event(self, name: str, **fields) -> tuple[str, dict]:
        return "event", {"event": name, "t": self.t, "sysid": self.sysid, **fields}

    def _heartbeat(self, msg, wall: float) -> list[tuple[str, dict]]:
        out = []
        self.last_heartbeat = wall
        if not self.connected:
            self.connected = True
            out.append(self._event("connected", mav_type=msg.type, autopilot=msg.autopilot))
        armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        if armed != self.armed:
            if self.armed is not None or armed:
                out.append(self._event("armed" if armed else "disarmed"))
            self.armed = armed
        mode = mode_name(msg.base_mode, msg.custom_mode)
        if mode != self.mode:
            out.append(self._event("mode", mode=mode, previous=self.mode,
                                   custom_mode=msg.custom_mode))
            self.mode = mode
        return out

    def _position(self, msg, wall: float) -> list[tuple[str, dict]]:
        self.t = msg.time_boot_ms / 1000.0
        ned = [msg.x, msg.y, msg.z]
        vned = [msg.vx, msg.vy, msg.vz]
        return [("state", {
            "t": self.t,
            "pos_enu": ned_to_enu(ned).tolist(), "vel_enu": ned_to_enu(vned).tolist(),
            "pos_ned": ned, "vel_ned": vned,
            "armed": self.armed, "mode": self.mode, "landed_state": self.landed_state,
            "source": self.source,
        })]

    def _sys_state(self, msg, wall: float) -> list[tuple[str, dict]]:
        state = LANDED_STATES.get(msg.landed_state, f"UNKNOWN_{msg.landed_state}")
        if state == self.landed_state:
            return []
        previous, self.landed_state = self.landed_state, state
        out = [self._event("landed_state", landed_state=state, previous=previous)]
        if state == "ON_GROUND" and previous in ("IN_AIR", "LANDING"):
            out.append(self._event("landed"))
        return out

    def _statustext(self, msg, wall: float) -> list[tuple[str, dict]]:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        return [self._event("statustext", severity=msg.severity, text=text.rstrip("\x00"))]


def connect_mavlink(connection: str):
    """Open a pymavlink connection (MAVLink 2, ardupilotmega dialect).

    Raises
    ------
    ValueError
        pymavlink cannot open it.
    """
    # pymavlink picks MAVLink 1 or 2 modules from the environment at connect time.
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    try:
        return mavutil.mavlink_connection(connection, dialect="ardupilotmega",
                                          autoreconnect=True)
    except Exception as exc:  # serial, socket and parse errors alike
        raise ValueError(f"cannot open MAVLink connection {connection!r}: {exc}") from None


def run_bridge(conn, tm: TelemetryPublisher, monitor: LinkMonitor, stop: threading.Event) -> int:
    """Forward the link to ``tm`` until ``stop`` is set; return the frames forwarded."""
    frames = 0
    while not stop.is_set():
        msg = conn.recv_match(blocking=True, timeout=0.2)
        wall = time.time()
        if msg is not None and msg.get_type() != "BAD_DATA":
            tm.mavlink(msg.get_type(), msg.get_msgbuf())
            frames += 1
            outputs = monitor.update(msg, wall)
        else:
            outputs = []
        for topic, fields in outputs + monitor.check_timeout(wall):
            tm.publish_json(topic, fields)
    return frames
