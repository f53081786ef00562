"""Settings and exit codes of the guidance node."""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.defaults import NODE_COMPID, NODE_MAVLINK, NODE_SYSID, SETPOINT_RATE, WIND_MODEL
from mavguide.guidance.closed_loop.law import GuidanceSettings
from mavguide.mavlink.signing import OFFBOARD_LINK_ID
from mavguide.model.gusts import GustProfile
from mavguide.model.physics import FALCON9, Vehicle

__all__ = ["EXIT_CODES", "EXIT_LANDED", "EXIT_NOT_LANDED", "EXIT_USAGE", "EXIT_REFUSED", "EXIT_SILENT",
           "EXIT_FAILSAFE", "EXIT_NO_PLAN", "EXIT_CRASHED", "EXIT_ABORTED", "LandingBounds", "NodeConfig",
           "NodeError", "VEHICLE_TYPES"]

EXIT_LANDED = 0
EXIT_NOT_LANDED = 1
EXIT_USAGE = 2
EXIT_REFUSED = 3
EXIT_SILENT = 4
EXIT_FAILSAFE = 5
EXIT_NO_PLAN = 6
EXIT_CRASHED = 7
EXIT_ABORTED = 8

#: Every exit code of ``mavguide node`` and what it means (docs/cli.md repeats it).
EXIT_CODES = {
    EXIT_LANDED: "landed: touchdown reported within the landing bounds",
    EXIT_NOT_LANDED: "not landed: the flight time ran out in the air",
    EXIT_USAGE: "bad command line or input file",
    EXIT_REFUSED: "the vehicle refused a command, or cannot be flown from where it is",
    EXIT_SILENT: "the vehicle went silent, or never answered",
    EXIT_FAILSAFE: "the vehicle left the flight (disarmed, left offboard, failsafe) before touchdown and could not "
                   "be taken back",
    EXIT_NO_PLAN: "no landing plan from the vehicle's state",
    EXIT_CRASHED: "crashed: touchdown outside the landing bounds",
    EXIT_ABORTED: "aborted by the node: no safe landing left (the engine short of thrust: it braked to the "
                  "ground), the terminal descent did not reach the ground in time, or the vehicle did not settle at "
                  "the start point",
}


VEHICLE_TYPES = ("auto", "plant_sim", "px4")


class NodeError(Exception):
    """A failure the node reports in one line and exits on."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class LandingBounds:
    """What counts as a landing: touchdown speeds and distance from the target.

    Defaults are a soft landing on a pad: a landing leg takes a couple of m/s
    vertically, little sideways, and the pad is some metres across.
    """

    max_vertical_speed: float = 2.0  # m/s
    max_horizontal_speed: float = 1.0  # m/s
    max_distance: float = 10.0  # m, horizontally from the target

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
    connect_timeout: float = 30.0  # s wall
    ack_timeout: float = 1.0  # s wall, first attempt; later attempts wait longer
    command_attempts: int = 6
    ready_timeout: float = 30.0  # s wall a vehicle may keep rejecting a command as not ready (temporarily)
    silence_timeout: float = 5.0  # s wall without any message from the vehicle
    blind_timeout: float = 0.25  # s wall without a message before the node stops sending setpoints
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
    vehicle_type: str = "auto"
    start: tuple | None = None  # ENU point above the pad to climb to first (a vehicle on the ground)
    terminal_height: float = 2.0  # m above the pad: the plans end there; then a velocity descent
    landing_speed: float = 0.5  # m/s down, from the terminal height to the ground (standard vehicles)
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
