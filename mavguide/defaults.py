"""The project's defaults, in one place: dataclasses and command lines read them here.

The bottom layer: it imports nothing, so every layer can use it. Frames and units
as everywhere (ENU, landing pad at the origin, SI units; see ``docs/design.md``).
"""
from __future__ import annotations

__all__ = [
    "TARGET_POSITION", "TARGET_VELOCITY", "PAPER_R0_LOW", "PAPER_R0_HIGH", "PAPER_V0_LOW",
    "PAPER_V0_HIGH", "DEMO_R0", "DEMO_V0", "HOME", "VEHICLE_NAME", "VEHICLE_SYSID", "VEHICLE_COMPID",
    "NODE_SYSID", "NODE_COMPID", "OFFBOARD_PORT", "GCS_PORT", "NODE_MAVLINK",
    "ZENOH_ROUTER_PORT", "ZENOH_RENDEZVOUS_PORT", "PLANT_RATE", "SETPOINT_RATE", "REPLAN_RATE",
    "LOSS_TIMEOUT", "AUTOPILOT", "BIND_HOST", "PX4_GCS_LOCAL_PORT", "PX4_OFFBOARD_LOCAL_PORT",
    "LOG_MAX_OPEN_FILES", "LOG_MAX_FILES", "LOG_MAX_KEYS", "WIND_MODEL", "WIND_MODEL_NAMES", "GUST_SCENARIOS",
    "GCS_LINK_ID", "OFFBOARD_LINK_ID", "PLAN_INTEGRATION_METHODS", "PLAN_INTEGRATION", "AUTOPILOTS",
    "DISARM_LAND", "LOCKSTEP_TRIGGERS",
    "FREEZE_TGO", "OBSERVER_GAIN", "DISTURBANCE_WALK", "CONNECT_TIMEOUT", "ACK_TIMEOUT", "SILENCE_TIMEOUT",
    "BLIND_TIMEOUT", "MAX_TOUCHDOWN_SPEED", "MAX_TOUCHDOWN_DRIFT", "MAX_TOUCHDOWN_DISTANCE", "VEHICLE_TYPE",
    "VEHICLE_TYPES", "TERMINAL_HEIGHT", "LANDING_SPEED",
]

# The paper's landing target (Sec. 5): on the pad, sinking at 0.1 m/s.
TARGET_POSITION = (0.0, 0.0, 0.0)  # m
TARGET_VELOCITY = (0.0, 0.0, -0.1)  # m/s

# Algorithm 1's integration of the sampled perturbation: the methods, and the default.
PLAN_INTEGRATION_METHODS = ("spectral", "cubic", "linear", "trapezoid", "rectangle")
PLAN_INTEGRATION = "spectral"

# The paper's box of initial states (Sec. 5), drawn uniformly.
PAPER_R0_LOW = (-1000.0, -1000.0, 8000.0)  # m
PAPER_R0_HIGH = (1000.0, 1000.0, 10000.0)
PAPER_V0_LOW = (-100.0, -100.0, -500.0)  # m/s
PAPER_V0_HIGH = (100.0, 100.0, -300.0)

# How the gusts enter the aerodynamics (the two readings of the paper's Eq. 38, docs/design.md
# section 3): "push" (a force from the gust alone) or "airspeed" (drag on v - w). The default is
# the one that reproduces the paper's gusty Tables 3-4 (docs/experiment.md).
WIND_MODEL = "airspeed"
WIND_MODEL_NAMES = ("push", "airspeed")
# The paper's gust scenarios (Sec. 5): none, uniform in direction, any.
GUST_SCENARIOS = ("none", "uni", "any")

# One state inside that box: the plant's and the planner's default start.
DEMO_R0 = (300.0, -200.0, 9000.0)
DEMO_V0 = (-30.0, 20.0, -400.0)

# Home = the landing pad (SpaceX LZ-1, Cape Canaveral): latitude, longitude (deg), altitude AMSL (m).
HOME = (28.485833, -80.544444, 3.0)

# Names and MAVLink identities.
VEHICLE_NAME = "rocket1"  # in the Zenoh keys mavguide/<vehicle>/...
VEHICLE_SYSID = 1
VEHICLE_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
NODE_SYSID = 245
NODE_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
# MAVLink 2 signing link ids of the plant's links (each link's frames carry its own).
GCS_LINK_ID = 0
OFFBOARD_LINK_ID = 1

# Ports, as PX4 SITL: the offboard (companion) link and the ground-station link.
OFFBOARD_PORT = 14540
GCS_PORT = 14550
NODE_MAVLINK = f"udpin:127.0.0.1:{OFFBOARD_PORT}"  # loopback for SITL: another host must be asked for
# PX4 SITL instance I binds 18570 + I (ground station) and 14580 + I (offboard) locally.
PX4_GCS_LOCAL_PORT = 18570
PX4_OFFBOARD_LOCAL_PORT = 14580
BIND_HOST = "127.0.0.1"  # the plant's sockets: loopback unless told otherwise
AUTOPILOT = "px4"  # the identity the plant shows
AUTOPILOTS = ("px4", "generic")
ZENOH_ROUTER_PORT = 7447  # what `mavguide router` listens on
ZENOH_RENDEZVOUS_PORT = 7449  # the loopback peers of the embedded default configuration

# Rates (Hz) and the vehicle's setpoint-loss timeout (s), as PX4's COM_OF_LOSS_T.
PLANT_RATE = 50.0
SETPOINT_RATE = 50.0
REPLAN_RATE = 10.0
LOSS_TIMEOUT = 1.0
# The plant's auto-disarm after touchdown (s, PX4's COM_DISARM_LAND), and what a lockstep plant steps
# on: a setpoint echoing the frame's time_boot_ms (echo, the default) or any accepted setpoint.
DISARM_LAND = 2.0
LOCKSTEP_TRIGGERS = ("echo", "setpoint")

# The closed loop: no replan below this time to go (s); the disturbance observer's gain; how fast the
# Kalman filter lets the unknown acceleration change (m/s^2/sqrt(s)).
FREEZE_TGO = 0.2
OBSERVER_GAIN = 0.5
DISTURBANCE_WALK = 0.25

# The node's waits (s of wall time): the vehicle's heartbeat and state, each COMMAND_ACK's first
# attempt, silence before giving up, and silence before it stops sending setpoints (below the
# vehicle's setpoint-loss timeout, so that failsafe can act).
CONNECT_TIMEOUT = 30.0
ACK_TIMEOUT = 1.0
SILENCE_TIMEOUT = 5.0
BLIND_TIMEOUT = 0.25

# What counts as landed: a landing leg takes a couple of m/s vertically, little sideways, and the
# pad is some metres across (m/s, m/s, m from the target).
MAX_TOUCHDOWN_SPEED = 2.0
MAX_TOUCHDOWN_DRIFT = 1.0
MAX_TOUCHDOWN_DISTANCE = 10.0

# The vehicles the node flies: plant_sim (its scen_t/sp_ms extensions), px4 (standard MAVLink alone),
# auto (px4 unless the vehicle stamps scen_t). A standard vehicle's plans end TERMINAL_HEIGHT (m)
# above the pad, then it descends at LANDING_SPEED (m/s).
VEHICLE_TYPE = "auto"
VEHICLE_TYPES = ("auto", "plant_sim", "px4")
TERMINAL_HEIGHT = 2.0
LANDING_SPEED = 0.5

# The logger's bounds: CSV/tlog files open at once, files created, keys counted one by one.
LOG_MAX_OPEN_FILES = 64
LOG_MAX_FILES = 1024
LOG_MAX_KEYS = 10_000
