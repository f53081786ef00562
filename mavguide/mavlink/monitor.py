"""Vehicle state and events from the messages of one MAVLink link (no I/O).

The guidance node and ``mavguide bridge`` both publish what :class:`LinkMonitor`
makes of the vehicle's HEARTBEAT, LOCAL_POSITION_NED, EXTENDED_SYS_STATE and
STATUSTEXT (plant_sim's ``Fault start: ...`` / ``Fault end: ...`` also as a ``fault`` event).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.mavlink.px4_modes import mode_name
from mavguide.mavlink.vocabulary import MAV_MODE_FLAG_SAFETY_ARMED, enum_names, is_autopilot_heartbeat
from mavguide.model.frames import ned_to_enu

__all__ = ["LinkMonitor", "LANDED_STATES"]

LANDED_STATES = enum_names("MAV_LANDED_STATE")
#: How plant_sim says a fault starts and ends (STATUSTEXT): published as a ``fault`` event too.
FAULT_TEXTS = {"Fault start: ": "start", "Fault end: ": "end"}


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
        text = (msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")).rstrip("\x00")
        out = [self._event("statustext", severity=msg.severity, text=text)]
        for prefix, phase in FAULT_TEXTS.items():
            if text.startswith(prefix):
                out.append(self._event("fault", phase=phase, fault=text[len(prefix):]))
        return out
