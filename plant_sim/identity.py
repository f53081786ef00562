"""Who the plant says it is: the autopilot it looks like to ground stations and SDKs (no I/O).

``px4`` (the default) is PX4's identity: MAV_AUTOPILOT_PX4, PX4's base_mode bits per mode,
integer parameters INT32 in PX4's bytewise encoding. ``generic`` is the plant's former identity
(MAV_AUTOPILOT_GENERIC, base_mode CUSTOM_MODE_ENABLED only, every parameter REAL32, SYS_STATUS
GEOFENCE and AHRS), for a
client that must not treat the plant as PX4. Both report MAV_TYPE_ROCKET: QGroundControl maps
it to its "Generic" vehicle class (``docs/plant_sim.md`` says what that changes).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink

__all__ = ["Identity", "IDENTITIES", "PX4", "GENERIC", "PX4_SENSORS", "PREARM"]

_S = mavlink
#: SYS_STATUS of a healthy PX4 vehicle on GPS: the sensors (gyro, accelerometer, magnetometer,
#: barometer, GPS), the controllers, the motor outputs and the AHRS present, enabled and healthy;
#: PREARM_CHECK present and enabled, healthy while the vehicle can arm. The plant has no geofence:
#: GEOFENCE is neither present nor enabled, but healthy (nothing breached), which is how MAVProxy
#: models "no fence" (present or enabled makes it report a fence, unhealthy a breach).
PX4_SENSORS = (
    _S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | _S.MAV_SYS_STATUS_SENSOR_3D_MAG
    | _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | _S.MAV_SYS_STATUS_SENSOR_GPS
    | _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | _S.MAV_SYS_STATUS_AHRS
)
PREARM = _S.MAV_SYS_STATUS_PREARM_CHECK
#: The former identity's SYS_STATUS: GEOFENCE and AHRS, always healthy.
_GENERIC_SENSORS = _S.MAV_SYS_STATUS_GEOFENCE | _S.MAV_SYS_STATUS_AHRS

_AUTO_FLAGS = (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
_BASE_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                      | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                      | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT)


@dataclass(frozen=True)
class Identity:
    """One autopilot identity.

    Parameters
    ----------
    name : str
    autopilot : int
        HEARTBEAT.autopilot (MAV_AUTOPILOT).
    mode_flags : bool
        Whether base_mode carries PX4's AUTO | STABILIZE | GUIDED bits in its auto and
        offboard modes (PX4's HEARTBEAT stream sets them whenever auto control is on).
    typed_params : bool
        Integer parameters go out as INT32, bytewise (PX4); else every one as REAL32.
    capabilities : int
        AUTOPILOT_VERSION.capabilities: only what the plant really does.
    sensor_bits : int
        SYS_STATUS sensors present, enabled and healthy.
    prearm : bool
        PREARM_CHECK is present, and healthy while the vehicle can arm.
    """

    name: str
    autopilot: int
    mode_flags: bool
    typed_params: bool
    capabilities: int
    sensor_bits: int
    prearm: bool
    mav_type: int = mavlink.MAV_TYPE_ROCKET

    def sensors(self, armable: bool) -> tuple[int, int]:
        """SYS_STATUS ``(present = enabled, health)``."""
        if not self.prearm:
            return self.sensor_bits, self.sensor_bits
        health = self.sensor_bits | _S.MAV_SYS_STATUS_GEOFENCE | (PREARM if armable else 0)
        return self.sensor_bits | PREARM, health

    def base_mode(self, custom_mode: int, armed: bool) -> int:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode_flags and px4_modes.decode(custom_mode)[0] in (px4_modes.MainMode.AUTO,
                                                                     px4_modes.MainMode.OFFBOARD):
            base |= _AUTO_FLAGS
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return base

    def param_wire(self, value: float, integer: bool) -> tuple[float, int]:
        """PARAM_VALUE's ``(param_value, param_type)`` of one parameter."""
        if integer and self.typed_params:
            # PX4 copies the int32's bytes into the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
            return struct.unpack("<f", struct.pack("<i", int(value)))[0], mavlink.MAV_PARAM_TYPE_INT32
        return float(value), mavlink.MAV_PARAM_TYPE_REAL32

    def param_from_wire(self, wire: float, param_type: int) -> float:
        """A PARAM_SET's value as a number (its bytes read as int32 when typed so)."""
        if self.typed_params and param_type == mavlink.MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", wire))[0])
        return float(wire)


PX4 = Identity("px4", mavlink.MAV_AUTOPILOT_PX4, True, True,
               _BASE_CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, PX4_SENSORS, True)
GENERIC = Identity("generic", mavlink.MAV_AUTOPILOT_GENERIC, False, False, _BASE_CAPABILITIES, _GENERIC_SENSORS, False)
IDENTITIES = {identity.name: identity for identity in (PX4, GENERIC)}
