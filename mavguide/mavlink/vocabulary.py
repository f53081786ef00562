"""MAVLink constants and small predicates shared by the node, the bridge and the plant.

Plain numbers from the MAVLink common dialect (checked against pymavlink's
``common``), kept here so each is spelled once.
"""
from __future__ import annotations

TYPE_MASK_ACCEL = 3135  # 0x0C3F: accelerations only; position, velocity, yaw, yaw rate ignored
FRAME_LOCAL_NED = 1
FORCE_SET = 512

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_CRITICAL = 5
MAV_STATE_EMERGENCY = 6
MAV_LANDED_STATE_ON_GROUND = 1
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_IN_PROGRESS = 5
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
PX4_MAIN_MODE_OFFBOARD = 6


def is_autopilot_heartbeat(msg) -> bool:
    """A HEARTBEAT from a vehicle's autopilot (not a ground station, not a companion)."""
    return msg.get_type() == "HEARTBEAT" and msg.type != MAV_TYPE_GCS and msg.autopilot != MAV_AUTOPILOT_INVALID
