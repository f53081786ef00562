"""Settings of one plant run (filled in by the command line)."""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.defaults import (
    AUTOPILOT,
    BIND_HOST,
    DEMO_R0,
    DEMO_V0,
    DISARM_LAND,
    GCS_PORT,
    HOME,
    LOCKSTEP_TRIGGERS,
    LOSS_TIMEOUT,
    OFFBOARD_PORT,
    PLANT_RATE,
    TARGET_POSITION,
    TARGET_VELOCITY,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    WIND_MODEL,
)
from mavguide.model.gusts import GustProfile
from mavguide.model.vehicle import FALCON9, Vehicle
from plant_sim.faults import Scheduled
from plant_sim.profile import IDEAL, VehicleProfile

Address = tuple[str, int]

SYSID = VEHICLE_SYSID
COMPID = VEHICLE_COMPID
#: What steps the lockstep: a setpoint echoing the waiting frame's time_boot_ms, or any accepted one.
ECHO, SETPOINT = LOCKSTEP_TRIGGERS


@dataclass(frozen=True)
class PlantConfig:
    """Everything a plant run needs; see ``docs/plant_sim.md`` for the meaning.

    Positions and velocities are ENU (m, m/s); times in seconds.
    """

    r0: tuple[float, float, float] = DEMO_R0
    v0: tuple[float, float, float] = DEMO_V0
    gusts: GustProfile = field(default_factory=GustProfile.calm)
    wind_label: str = "none"  # none | uni | any | file (for the SCN_WIND parameter)
    seed: int = 0
    lockstep: bool = False
    rate: float = PLANT_RATE  # Hz, dynamics step rate
    speedup: float = 1.0  # real-time mode only
    gcs: Address | None = ("127.0.0.1", GCS_PORT)  # None: no ground-station link (a headless run)
    offboard: Address = ("127.0.0.1", OFFBOARD_PORT)
    loss_timeout: float = LOSS_TIMEOUT  # s: of both sim and wall time (real-time mode), of wall time (lockstep)
    exit_on_touchdown: bool = False
    r_f: tuple[float, float, float] = TARGET_POSITION
    v_f: tuple[float, float, float] = TARGET_VELOCITY
    home: tuple[float, float, float] = HOME  # lat deg, lon deg, alt m AMSL (the pad: SpaceX LZ-1)
    thrust_limit: float = 0.0  # m/s^2; 0 = unlimited (the paper)
    vehicle: Vehicle = FALCON9  # nominal: what the guidance models; the profile makes the true one
    profile: VehicleProfile = IDEAL  # the vehicle's imperfections (docs/plant_sim.md)
    vehicle_seed: int | None = None  # seed of the sensors' noise; None: the gust seed
    wind_model: str = WIND_MODEL  # how the gusts enter the drag: push | airspeed
    resend_period: float = 0.2  # s wall: lockstep re-sends the waiting state this often
    exit_delay: float = 0.5  # s wall between touchdown and exit (--exit-on-touchdown)
    autopilot: str = AUTOPILOT  # identity: px4 | generic (plant_sim.identity)
    sysid: int = SYSID  # MAVLink system id (1 + instance with --instance)
    instance: int = 0  # PX4 SITL instance number (AUTOPILOT_VERSION uid = instance + 1)
    bind: str = BIND_HOST  # local interface of both sockets
    gcs_local_port: int = 0  # local UDP port of each link; 0 = ephemeral
    offboard_local_port: int = 0
    lockstep_trigger: str = ECHO  # lockstep steps on: echo (time_boot_ms echoed) | setpoint (any)
    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing on both links
    offboard_controller: tuple[int, int] | None = None  # (sysid, compid) of the only setpoint source; None: first
    standard_only: bool = False  # send no private message (NAMED_VALUE scen_t, sp_ms, thr_clip, td_*)
    faults: tuple[Scheduled, ...] = ()  # the fault schedule (--faults FILE, plant_sim.faults)
    failure_injection: bool = False  # SYS_FAILURE_EN at start: MAV_CMD_INJECT_FAILURE allowed
    disarm_land: float = DISARM_LAND  # s after touchdown until the auto-disarm (COM_DISARM_LAND); <= 0: never

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @property
    def sensor_seed(self) -> int:
        return self.seed if self.vehicle_seed is None else self.vehicle_seed
