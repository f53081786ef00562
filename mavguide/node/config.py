"""Settings of the guidance node (its exit codes: :mod:`mavguide.node.exits`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.defaults import (
    ACK_TIMEOUT,
    BLIND_TIMEOUT,
    CONNECT_TIMEOUT,
    LANDING_SPEED,
    MAX_TOUCHDOWN_DISTANCE,
    MAX_TOUCHDOWN_DRIFT,
    MAX_TOUCHDOWN_SPEED,
    NODE_COMPID,
    NODE_MAVLINK,
    NODE_SYSID,
    OFFBOARD_LINK_ID,
    SETPOINT_RATE,
    SILENCE_TIMEOUT,
    TERMINAL_HEIGHT,
    VEHICLE_TYPE,
    VEHICLE_TYPES,
    WIND_MODEL,
)
from mavguide.guidance.closed_loop.law import GuidanceSettings
from mavguide.model.gusts import GustProfile
from mavguide.model.vehicle import FALCON9, Vehicle

__all__ = ["LandingBounds", "NodeConfig"]


@dataclass(frozen=True)
class LandingBounds:
    """What counts as a landing: touchdown speeds and distance from the target.

    The defaults (:mod:`mavguide.defaults`) are a soft landing on a pad.
    """

    max_vertical_speed: float = MAX_TOUCHDOWN_SPEED  # m/s
    max_horizontal_speed: float = MAX_TOUCHDOWN_DRIFT  # m/s
    max_distance: float = MAX_TOUCHDOWN_DISTANCE  # m, horizontally from the target

    def __post_init__(self):
        for name in ("max_vertical_speed", "max_horizontal_speed", "max_distance"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"landing bounds: {name} must be positive")


@dataclass(frozen=True)
class NodeConfig:
    """Settings of the node (see ``mavguide node --help``)."""

    mavlink: str = NODE_MAVLINK
    rate: float = SETPOINT_RATE
    guidance: GuidanceSettings = GuidanceSettings()
    oracle_wind: GustProfile | None = None
    wind_model: str = WIND_MODEL  # how the guidance believes the gusts enter the drag
    sysid: int = 0  # the vehicle flown; 0: the first that completes the handshake
    compid: int = 0  # its autopilot component; 0: the one whose heartbeat came
    bounds: LandingBounds = field(default_factory=LandingBounds)
    stream_before_offboard: float = 1.0  # s of vehicle time
    connect_timeout: float = CONNECT_TIMEOUT  # s wall
    ack_timeout: float = ACK_TIMEOUT  # s wall, first attempt; later attempts wait longer
    command_attempts: int = 6
    ready_timeout: float = 30.0  # s wall a vehicle may keep rejecting a command as not ready (temporarily)
    silence_timeout: float = SILENCE_TIMEOUT  # s wall without any message from the vehicle
    blind_timeout: float = BLIND_TIMEOUT  # s wall without a message before the node stops sending setpoints
    source_system: int = NODE_SYSID
    source_component: int = NODE_COMPID
    max_flight_time: float = 600.0  # s of scenario time
    terminal_timeout: float = 120.0  # s of scenario time in the terminal descent before aborting
    report_wait: float = 2.0  # s wall to wait for the vehicle's touchdown report
    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing of the link
    vehicle_link_id: int = OFFBOARD_LINK_ID  # the signing link id of the vehicle's frames to us
    vehicle: Vehicle = FALCON9  # the vehicle the plans are made for (its mass and drag)
    #: plant_sim (its scen_t/sp_ms extensions), px4 (standard MAVLink alone), auto: px4 unless the
    #: vehicle stamps scen_t
    vehicle_type: str = VEHICLE_TYPE
    start: tuple | None = None  # ENU point above the pad to climb to first (a vehicle on the ground)
    terminal_height: float = TERMINAL_HEIGHT  # m above the pad: the plans end there; then a velocity descent
    landing_speed: float = LANDING_SPEED  # m/s down, from the terminal height to the ground (standard vehicles)
    climb_timeout: float = 120.0  # s of vehicle time to reach the start point and settle there
    disarm_wait: float = 15.0  # s of vehicle time after touchdown for the vehicle to disarm itself
    #: a vehicle that left offboard in flight is taken back once heard again (node/resume.py); off: a
    #: pilot's or ground station's mode change, and the vehicle's own failsafe, end the flight (exit 5)
    take_back: bool = False

    def __post_init__(self):
        if not self.blind_timeout < self.silence_timeout:
            raise ValueError("the blind timeout must be shorter than the silence timeout")
        if self.command_attempts < 1:
            raise ValueError("command attempts must be at least 1")
        if self.vehicle_type not in VEHICLE_TYPES:
            raise ValueError(f"vehicle type must be one of {', '.join(VEHICLE_TYPES)} (got {self.vehicle_type!r})")
