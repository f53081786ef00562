"""Builders of the plant's outgoing MAVLink messages (pymavlink objects, no I/O).

Every function maps plain data (numpy arrays in ENU, flags) to one pymavlink
message object; the links pack and send them.
"""
from __future__ import annotations

import math

import numpy as np

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.protocol_version import ProtocolVersionMessage
from mavguide.mavlink.vocabulary import HEARTBEAT_MAVLINK_VERSION
from mavguide.model.frames import enu_to_ned
from mavguide.model.vehicle import R_EARTH
from plant_sim.identity import Identity

INT16_MAX = 32767
UINT16_MAX = 65535

# flight_sw_version bytes: major, minor, patch, release type (0.1.0, official)
FLIGHT_SW_VERSION = int.from_bytes(bytes([0, 1, 0, mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL]), "big")
MAVLINK_VERSION = 200  # PROTOCOL_VERSION: MAVLink 2 (x100), and 1 is understood
GPS_SATELLITES = 12
GPS_DOP = 80  # HDOP, VDOP x100 (0.8: a good fix)


def heartbeat(identity: Identity, mode: int, armed: bool, system_status: int):
    return mavlink.MAVLink_heartbeat_message(
        identity.mav_type, identity.autopilot, identity.base_mode(mode, armed), mode, system_status,
        HEARTBEAT_MAVLINK_VERSION,
    )


def local_position(ms: int, r_enu, v_enu):
    n, e, d = enu_to_ned(r_enu)
    vn, ve, vd = enu_to_ned(v_enu)
    return mavlink.MAVLink_local_position_ned_message(ms, n, e, d, vn, ve, vd)


#: ODOMETRY's covariance layout: the upper-right triangle of a 6x6 matrix, row by row; the
#: diagonal entries sit at these indices (x, y, z, then roll, pitch, yaw or their rates).
COVARIANCE_DIAGONAL = (0, 6, 11, 15, 18, 20)


def _covariance(sigma: float) -> list[float]:
    """A 21-entry covariance: sigma^2 on the three linear axes, the rest unknown (NaN), as PX4 fills
    what its estimator does not know."""
    cov = [math.nan] * 21
    for i in COVARIANCE_DIAGONAL[:3]:
        cov[i] = sigma * sigma
    return cov


def odometry(usec: int, r_enu, v_enu, direction_enu, sigma_r: float, sigma_v: float):
    """ODOMETRY as PX4 sends it: position and velocity in MAV_FRAME_LOCAL_NED (the child frame too,
    which puts the velocity in the local frame), the attitude quaternion, the noise's variances."""
    n, e, d = enu_to_ned(r_enu)
    vn, ve, vd = enu_to_ned(v_enu)
    q = euler_to_quaternion(*thrust_attitude(direction_enu))
    return mavlink.MAVLink_odometry_message(
        usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, n, e, d, q, vn, ve, vd, 0.0, 0.0, 0.0,
        _covariance(sigma_r), _covariance(sigma_v), 0, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 0,
    )


def named_float(ms: int, name: str, value: float):
    return mavlink.MAVLink_named_value_float_message(ms, name.encode("ascii"), float(value))


def named_int(ms: int, name: str, value: int):
    return mavlink.MAVLink_named_value_int_message(ms, name.encode("ascii"), int(value))


def _clamp16(x: float) -> int:
    """cm/s into int16 (the descent starts at -400 m/s = -40000 cm/s, beyond int16)."""
    return int(max(-INT16_MAX, min(INT16_MAX, round(x))))


def lat_lon_e7(r_enu, home) -> tuple[int, int]:
    """Latitude, longitude (degE7) of a local position around home (flat Earth: the landing
    happens within a few km of the pad), the latitude held to the poles, the longitude wrapped."""
    lat0, lon0, _ = home
    east, north = float(r_enu[0]), float(r_enu[1])
    lat = min(max(lat0 + math.degrees(north / R_EARTH), -90.0), 90.0)
    lon = (lon0 + math.degrees(east / (R_EARTH * math.cos(math.radians(lat0)))) + 180.0) % 360.0 - 180.0
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def _course_cdeg(vn: float, ve: float) -> int:
    """Course over ground in cdeg, 65535 (unknown) below 0.1 m/s."""
    return UINT16_MAX if math.hypot(vn, ve) < 10.0 else int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000


def global_position(ms: int, r_enu, v_enu, home):
    """GLOBAL_POSITION_INT from the local position around home."""
    lat, lon = lat_lon_e7(r_enu, home)
    up = float(r_enu[2])
    vn, ve, vd = enu_to_ned(v_enu) * 100.0
    return mavlink.MAVLink_global_position_int_message(
        ms, lat, lon, int(round((home[2] + up) * 1000)),
        int(round(up * 1000)), _clamp16(vn), _clamp16(ve), _clamp16(vd), _course_cdeg(vn, ve),
    )


def gps_raw_int(usec: int, r_enu, v_enu, home, sigma_r: float, sigma_v: float):
    """GPS_RAW_INT of a 3D fix at the reported position: ground speed and course from the
    velocity, accuracies from the sensors' noise (1 mm, 1 mm/s at least)."""
    lat, lon = lat_lon_e7(r_enu, home)
    vn, ve, _ = enu_to_ned(v_enu) * 100.0
    speed = int(min(round(math.hypot(vn, ve)), UINT16_MAX - 1))
    alt = int(round((home[2] + float(r_enu[2])) * 1000))
    acc_r, acc_v = max(1, int(round(sigma_r * 1000))), max(1, int(round(sigma_v * 1000)))
    return mavlink.MAVLink_gps_raw_int_message(
        usec, mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, GPS_DOP, GPS_DOP, speed, _course_cdeg(vn, ve),
        GPS_SATELLITES, alt, acc_r, acc_r, acc_v, 0, 0,
    )


def system_time(unix_usec: int, ms: int):
    return mavlink.MAVLink_system_time_message(unix_usec, ms)


def protocol_version():
    return ProtocolVersionMessage(MAVLINK_VERSION, 100, MAVLINK_VERSION, [0] * 8, [0] * 8)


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


def sys_status(identity: Identity, armable: bool, errors_comm: int, rejected: int, unknown: int):
    def u16(x):
        return int(min(x, UINT16_MAX))

    present, health = identity.sensors(armable)
    return mavlink.MAVLink_sys_status_message(
        present, present, health, 0, UINT16_MAX, -1, -1, 0,
        u16(errors_comm), u16(rejected), u16(unknown), 0, 0,
    )


def home_position(home, usec: int):
    lat, lon, alt = home
    return mavlink.MAVLink_home_position_message(
        int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, usec,
    )


def autopilot_version(capabilities: int, uid: int):
    return mavlink.MAVLink_autopilot_version_message(
        capabilities, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
    )


def statustext(severity: int, text: str):
    data = text.encode("ascii", errors="replace")[:50]
    return mavlink.MAVLink_statustext_message(severity, data, 0, 0)


def command_ack(command: int, result: int, target: tuple[int, int]):
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target[0], target[1])


def param_value(name: str, wire: tuple[float, int], count: int, index: int):
    """PARAM_VALUE; ``wire`` is ``(param_value, param_type)`` as the identity encodes it."""
    return mavlink.MAVLink_param_value_message(name.encode("ascii"), wire[0], wire[1], count, index)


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
