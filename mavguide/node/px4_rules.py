"""PX4's offboard conventions, as the node keeps them for a standard vehicle (pure, no I/O)."""
from __future__ import annotations

import numpy as np

from mavguide.mavlink.dialect import mavlink
from mavguide.model.vehicle import G0

__all__ = ["TYPE_MASK_POSITION", "TYPE_MASK_HOLD", "TYPE_MASK_DESCENT", "MAV_CMD_SET_MESSAGE_INTERVAL",
           "MAX_DISTURBANCE", "MULTICOPTERS", "stream_intervals", "decoupled", "over_pad"]

#: SET_POSITION_TARGET_LOCAL_NED type_mask (yaw and yaw rate ignored): position only (the climb); the
#: position with a velocity feed-forward (the hold); the horizontal position with the velocity (the
#: descent: PX4 holds the pad's position, the feed-forward added, while it descends).
TYPE_MASK_POSITION = 0b110111111000
TYPE_MASK_HOLD = 0b110111000000
TYPE_MASK_DESCENT = 0b110111000100
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
STATE_RATE = 50.0  # Hz of LOCAL_POSITION_NED asked of a standard vehicle
#: Streams PX4 sends on its offboard link that the node never reads: ATTITUDE, ATTITUDE_QUATERNION,
#: GLOBAL_POSITION_INT, SERVO_OUTPUT_RAW, VFR_HUD, ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED,
#: HIGHRES_IMU, ALTITUDE, ODOMETRY. (DISTANCE_SENSOR stays: the descent's crawl reads it.)
UNREAD_STREAMS = (30, 31, 33, 36, 74, 83, 85, 105, 141, 331)
#: HEARTBEAT types flown as PX4 flies a multicopter (a climb on position setpoints, the last metres
#: on a velocity setpoint, the tilt law of :func:`decoupled`); any other vehicle (a rocket) is flown
#: on acceleration setpoints alone.
MULTICOPTERS = frozenset({mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_TYPE_COAXIAL, mavlink.MAV_TYPE_HELICOPTER,
                          mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_TYPE_TRICOPTER,
                          mavlink.MAV_TYPE_DODECAROTOR, mavlink.MAV_TYPE_DECAROTOR})

#: The descent holds its height until the vehicle is over the pad: this close (m) and this slow (m/s)
#: horizontally, or after :data:`HOLD_MAX` s of vehicle time (PX4's estimate wanders by about 0.1 m).
OVER_PAD, OVER_PAD_SPEED, HOLD_MAX = 0.15, 0.1, 20.0
MAX_DISTURBANCE = 8.0  # m/s^2 the observer may take for a standard vehicle (SIH's drag: 1 m/s^2 per m/s)


def stream_intervals() -> dict[int, float]:
    """MAV_CMD_SET_MESSAGE_INTERVAL's (message id -> interval in us, -1 off): the state at
    :data:`STATE_RATE`, the unread streams off."""
    return {32: 1e6 / STATE_RATE, **{msg_id: -1.0 for msg_id in UNREAD_STREAMS}}


def decoupled(a_sp_ned) -> np.ndarray:
    """The acceleration setpoint that makes PX4 fly ``a_sp_ned``: PX4 tilts to ``(-ax, -ay, g)`` and
    sets the vertical thrust for ``az`` (MPC_ACC_DECOUPLE = 1), so the horizontal acceleration it
    makes is ``a_h (g - az) / g``; ask for ``a_h g / (g - az)``."""
    a = np.array(a_sp_ned, dtype=float)
    a[:2] *= G0 / max(G0 - a[2], 0.1 * G0)
    return a



def over_pad(offset_enu, drift_enu, held_s: float) -> bool:
    """Whether the descent may go down: the vehicle is over the pad (``offset_enu`` from it), its
    position moving slowly sideways (``drift_enu``, m/s), or has held for :data:`HOLD_MAX`. A descent
    begun off the pad or still moving sideways lands where PX4's position control has got to by the
    ground, not on the pad."""
    offset, v = np.asarray(offset_enu, dtype=float), np.asarray(drift_enu, dtype=float)
    near = float(np.hypot(offset[0], offset[1])) <= OVER_PAD and float(np.hypot(v[0], v[1])) <= OVER_PAD_SPEED
    return near or held_s >= HOLD_MAX
