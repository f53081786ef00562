"""Periodic message streams of one link and their MAV_CMD_SET_MESSAGE_INTERVAL state.

State streams run on sim time (they describe the simulated vehicle: in lockstep
they follow the client's pace); status streams (HEARTBEAT, SYS_STATUS,
HOME_POSITION) run on wall time so that a ground station sees a live vehicle
even while a lockstep client is paused.
"""
from __future__ import annotations

from dataclasses import dataclass

from mavguide.mavlink.dialect import mavlink

SIM = "sim"
WALL = "wall"
EVERY_FRAME = 0.0
EPS = 1e-9

HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
NAMED_VALUE_FLOAT = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
GPS_RAW_INT = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT
SYSTEM_TIME = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY
TIMESYNC = mavlink.MAVLINK_MSG_ID_TIMESYNC
TIMESYNC_INTERVAL = 0.1  # s of sim time: PX4 sends a TIMESYNC request at 10 Hz on its offboard link

#: (default interval s, clock) of the GCS link's streams.
GCS_DEFAULTS = {
    HEARTBEAT: (1.0, WALL),
    SYS_STATUS: (1.0, WALL),
    HOME_POSITION: (1.0, WALL),
    SYSTEM_TIME: (1.0, WALL),
    GLOBAL_POSITION_INT: (0.1, SIM),
    GPS_RAW_INT: (0.2, SIM),
    LOCAL_POSITION_NED: (0.1, SIM),
    ATTITUDE: (0.1, SIM),
    ATTITUDE_QUATERNION: (0.1, SIM),
    EXTENDED_SYS_STATE: (0.1, SIM),
}
#: The offboard link: the same, plus the state (LOCAL_POSITION_NED, ODOMETRY and the
#: NAMED_VALUE_FLOAT ``scen_t``) in every frame and PX4's TIMESYNC requests.
OFFBOARD_DEFAULTS = {**GCS_DEFAULTS, LOCAL_POSITION_NED: (EVERY_FRAME, SIM), ODOMETRY: (EVERY_FRAME, SIM),
                     NAMED_VALUE_FLOAT: (EVERY_FRAME, SIM), TIMESYNC: (TIMESYNC_INTERVAL, SIM)}
#: Not streams SET_MESSAGE_INTERVAL may change: HEARTBEAT keeps the link alive; the TIMESYNC
#: requests are PX4's time-sync protocol, not a telemetry stream.
FIXED = {HEARTBEAT, TIMESYNC}
#: The private streams, which ``--standard-only`` leaves out.
PRIVATE = {NAMED_VALUE_FLOAT}


def link_defaults(link: str, standard_only: bool) -> dict[int, tuple[float, str]]:
    """The streams of one link (``gcs`` or ``offboard``), without the private ones if asked."""
    defaults = OFFBOARD_DEFAULTS if link == "offboard" else GCS_DEFAULTS
    return {mid: iv for mid, iv in defaults.items() if not (standard_only and mid in PRIVATE)}


@dataclass
class Stream:
    default: float
    clock: str
    interval: float | None  # s; None = disabled; 0 = every frame
    next_due: float = 0.0


class StreamSet:
    """The streams of one link."""

    def __init__(self, defaults: dict[int, tuple[float, str]]):
        self._streams = {mid: Stream(iv, clock, iv) for mid, (iv, clock) in defaults.items()}

    def due(self, clock: str, now: float) -> list[int]:
        """Message ids due at ``now`` on ``clock``; advances their deadlines."""
        ready = []
        for mid, s in self._streams.items():
            if s.clock != clock or s.interval is None or now + EPS < s.next_due:
                continue
            ready.append(mid)
            s.next_due = s.next_due + s.interval
            if s.next_due + EPS < now:  # fell behind (paused clock): no burst
                s.next_due = now + s.interval
        return ready

    def set_interval(self, message_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default.

        Returns False if the message is not a stream of this link or is fixed.
        """
        s = self._streams.get(message_id)
        if s is None or message_id in FIXED:
            return False
        if interval_us < 0:
            s.interval = None
        elif interval_us == 0:
            s.interval = s.default
        else:
            s.interval = interval_us * 1e-6
        return True

    def interval_us(self, message_id: int) -> int | None:
        """Current interval (us, -1 disabled, 0 every frame), None if not a stream."""
        s = self._streams.get(message_id)
        if s is None:
            return None
        return -1 if s.interval is None else int(round(s.interval * 1e6))
