"""MAVLink names shared by the node, the bridge and the plant, from the dialect.

Every number here is the generated constant of :mod:`mavguide.mavlink.dialect`
(or built from several), so each is spelled once and cannot drift from the
dialect. The two facts the dialect has no enum for are named here, and
``tests/test_mavlink.py`` checks them against the dialect's own text.
"""
from __future__ import annotations

from mavguide.mavlink.dialect import mavlink as _m
from mavguide.mavlink.px4_modes import MainMode

#: SET_POSITION_TARGET_LOCAL_NED type_mask: accelerations only (position,
#: velocity, yaw and yaw rate ignored; not a force).
TYPE_MASK_ACCEL = (
    _m.POSITION_TARGET_TYPEMASK_X_IGNORE | _m.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | _m.POSITION_TARGET_TYPEMASK_Z_IGNORE | _m.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | _m.POSITION_TARGET_TYPEMASK_VY_IGNORE | _m.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | _m.POSITION_TARGET_TYPEMASK_YAW_IGNORE | _m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
FORCE_SET = _m.POSITION_TARGET_TYPEMASK_FORCE_SET
FRAME_LOCAL_NED = _m.MAV_FRAME_LOCAL_NED

#: MAV_CMD_COMPONENT_ARM_DISARM param2 value that forces arming/disarming
#: (e.g. disarming in flight); named only in the command's description.
FORCE_ARM_DISARM = 21196
#: HEARTBEAT.mavlink_version: fixed by the protocol (the generated encoder's default).
HEARTBEAT_MAVLINK_VERSION = 3

MAV_TYPE_GCS = _m.MAV_TYPE_GCS
MAV_TYPE_ONBOARD_CONTROLLER = _m.MAV_TYPE_ONBOARD_CONTROLLER
MAV_AUTOPILOT_INVALID = _m.MAV_AUTOPILOT_INVALID
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = _m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = _m.MAV_MODE_FLAG_SAFETY_ARMED
MAV_STATE_CRITICAL = _m.MAV_STATE_CRITICAL
MAV_STATE_EMERGENCY = _m.MAV_STATE_EMERGENCY
MAV_LANDED_STATE_ON_GROUND = _m.MAV_LANDED_STATE_ON_GROUND
MAV_SENSOR_ROTATION_PITCH_270 = _m.MAV_SENSOR_ROTATION_PITCH_270  # a distance sensor facing down
MAV_RESULT_ACCEPTED = _m.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = _m.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_IN_PROGRESS = _m.MAV_RESULT_IN_PROGRESS
MAV_CMD_DO_SET_MODE = _m.MAV_CMD_DO_SET_MODE
MAV_CMD_COMPONENT_ARM_DISARM = _m.MAV_CMD_COMPONENT_ARM_DISARM
PX4_MAIN_MODE_OFFBOARD = int(MainMode.OFFBOARD)


def enum_names(enum: str) -> dict[int, str]:
    """``value -> name without the enum prefix`` of one dialect enum (no ``ENUM_END``),
    e.g. ``enum_names("MAV_LANDED_STATE")[1] == "ON_GROUND"``."""
    prefix = enum + "_"
    return {value: entry.name.removeprefix(prefix) for value, entry in _m.enums[enum].items()
            if not entry.name.endswith("_ENUM_END")}


def is_autopilot_heartbeat(msg) -> bool:
    """A HEARTBEAT from a vehicle's autopilot (not a ground station, not a companion)."""
    return msg.get_type() == "HEARTBEAT" and msg.type != MAV_TYPE_GCS and msg.autopilot != MAV_AUTOPILOT_INVALID
