"""Builders of the plant's outgoing MAVLink messages (pymavlink objects, no I/O).

Every function maps plain data (numpy arrays in ENU, flags) to one pymavlink
message object; the links pack and send them.
"""
from __future__ import annotations

import math

import numpy as np

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.vocabulary import HEARTBEAT_MAVLINK_VERSION
from mavguide.model.frames import enu_to_ned
from mavguide.model.physics import R_EARTH

INT16_MAX = 32767
UINT16_MAX = 65535

# What the plant reports present/enabled/healthy in SYS_STATUS. GEOFENCE must be
# healthy or MAVProxy reports a fence breach.
SENSORS = mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_AHRS

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
# flight_sw_version bytes: major, minor, patch, release type (0.1.0, official)
FLIGHT_SW_VERSION = int.from_bytes(bytes([0, 1, 0, mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL]), "big")


def heartbeat(mode: int, armed: bool, system_status: int):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_GENERIC, base, mode, system_status,
        HEARTBEAT_MAVLINK_VERSION,
    )


def local_position(ms: int, r_enu, v_enu):
    n, e, d = enu_to_ned(r_enu)
    vn, ve, vd = enu_to_ned(v_enu)
    return mavlink.MAVLink_local_position_ned_message(ms, n, e, d, vn, ve, vd)


def named_float(ms: int, name: str, value: float):
    return mavlink.MAVLink_named_value_float_message(ms, name.encode("ascii"), float(value))


def named_int(ms: int, name: str, value: int):
    return mavlink.MAVLink_named_value_int_message(ms, name.encode("ascii"), int(value))


def _clamp16(x: float) -> int:
    """cm/s into int16 (the descent starts at -400 m/s = -40000 cm/s, beyond int16)."""
    return int(max(-INT16_MAX, min(INT16_MAX, round(x))))


def global_position(ms: int, r_enu, v_enu, home):
    """GLOBAL_POSITION_INT from the local position around home (flat Earth: the
    landing happens within a few km of the pad)."""
    lat0, lon0, alt0 = home
    east, north, up = (float(x) for x in r_enu)
    lat = lat0 + math.degrees(north / R_EARTH)
    lon = lon0 + math.degrees(east / (R_EARTH * math.cos(math.radians(lat0))))
    vn, ve, vd = enu_to_ned(v_enu) * 100.0
    ground = math.hypot(vn, ve)
    hdg = UINT16_MAX if ground < 10.0 else int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000
    return mavlink.MAVLink_global_position_int_message(
        ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 + up) * 1000)),
        int(round(up * 1000)), _clamp16(vn), _clamp16(ve), _clamp16(vd), hdg,
    )


def thrust_attitude(direction_enu) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a body x axis along the thrust direction.

    The rocket's nose (body x) points along the thrust: vertical thrust is pitch
    +90 deg; yaw is the azimuth of the horizontal thrust component (0 when vertical).
    """
    n, e, d = enu_to_ned(direction_enu)
    norm = math.sqrt(n * n + e * e + d * d)
    if norm == 0.0:
        return 0.0, math.pi / 2, 0.0
    pitch = math.asin(max(-1.0, min(1.0, -d / norm)))
    yaw = math.atan2(e, n) if math.hypot(n, e) > 1e-9 * norm else 0.0
    return 0.0, pitch, yaw


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX Euler angles -> quaternion ``[w, x, y, z]`` (MAVLink's q1..q4)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def attitude(ms: int, direction_enu):
    roll, pitch, yaw = thrust_attitude(direction_enu)
    return mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, 0.0, 0.0, 0.0)


def attitude_quaternion(ms: int, direction_enu):
    q = euler_to_quaternion(*thrust_attitude(direction_enu))
    return mavlink.MAVLink_attitude_quaternion_message(ms, *q, 0.0, 0.0, 0.0, [0.0] * 4)


def extended_sys_state(landed_state: int):
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed_state)


def sys_status(errors_comm: int, rejected: int, unknown: int):
    def u16(x):
        return int(min(x, UINT16_MAX))

    return mavlink.MAVLink_sys_status_message(
        SENSORS, SENSORS, SENSORS, 0, UINT16_MAX, -1, -1, 0,
        u16(errors_comm), u16(rejected), u16(unknown), 0, 0,
    )


def home_position(home, usec: int):
    lat, lon, alt = home
    return mavlink.MAVLink_home_position_message(
        int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, usec,
    )


def autopilot_version():
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18
    )


def statustext(severity: int, text: str):
    data = text.encode("ascii", errors="replace")[:50]
    return mavlink.MAVLink_statustext_message(severity, data, 0, 0)


def command_ack(command: int, result: int, target: tuple[int, int]):
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target[0], target[1])


def param_value(name: str, value: float, count: int, index: int):
    return mavlink.MAVLink_param_value_message(
        name.encode("ascii"), float(value), mavlink.MAV_PARAM_TYPE_REAL32, count, index
    )


def mission_count(target: tuple[int, int], mission_type: int):
    return mavlink.MAVLink_mission_count_message(target[0], target[1], 0, mission_type)


def mission_ack(target: tuple[int, int], result: int, mission_type: int):
    return mavlink.MAVLink_mission_ack_message(target[0], target[1], result, mission_type)


def message_interval(message_id: int, interval_us: int):
    return mavlink.MAVLink_message_interval_message(message_id, interval_us)


def timesync(tc1: int, ts1: int):
    return mavlink.MAVLink_timesync_message(tc1, ts1)


def as_float_list(vec) -> list[float]:
    return [float(x) for x in np.asarray(vec, dtype=float)]
