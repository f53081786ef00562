"""Settings of one plant run (filled in by the command line)."""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.defaults import WIND_MODEL
from mavguide.model.gusts import GustProfile
from mavguide.model.physics import FALCON9, Vehicle
from plant_sim.profile import IDEAL, VehicleProfile

Address = tuple[str, int]

DEFAULT_R0 = (300.0, -200.0, 9000.0)  # m, ENU, inside the paper's ranges
DEFAULT_V0 = (-30.0, 20.0, -400.0)  # m/s
DEFAULT_RF = (0.0, 0.0, 0.0)
DEFAULT_VF = (0.0, 0.0, -0.1)
# Home = the landing pad (SpaceX LZ-1, Cape Canaveral): the local frame's origin.
DEFAULT_HOME = (28.485833, -80.544444, 3.0)

SYSID = 1
COMPID = 1


@dataclass(frozen=True)
class PlantConfig:
    """Everything a plant run needs; see ``docs/plant_sim.md`` for the meaning.

    Positions and velocities are ENU (m, m/s); times in seconds.
    """

    r0: tuple[float, float, float] = DEFAULT_R0
    v0: tuple[float, float, float] = DEFAULT_V0
    gusts: GustProfile = field(default_factory=GustProfile.calm)
    wind_label: str = "none"  # none | uni | any | file (for the SCN_WIND parameter)
    seed: int = 0
    lockstep: bool = False
    rate: float = 50.0  # Hz, dynamics step rate
    speedup: float = 1.0  # real-time mode only
    gcs: Address = ("127.0.0.1", 14550)
    offboard: Address = ("127.0.0.1", 14540)
    loss_timeout: float = 1.0  # s: sim time (real-time mode) or wall time (lockstep)
    exit_on_touchdown: bool = False
    r_f: tuple[float, float, float] = DEFAULT_RF
    v_f: tuple[float, float, float] = DEFAULT_VF
    home: tuple[float, float, float] = DEFAULT_HOME  # lat deg, lon deg, alt m AMSL
    thrust_limit: float = 0.0  # m/s^2; 0 = unlimited (the paper)
    vehicle: Vehicle = FALCON9  # nominal: what the guidance models; the profile makes the true one
    profile: VehicleProfile = IDEAL  # the vehicle's imperfections (docs/plant_sim.md)
    vehicle_seed: int | None = None  # seed of the sensors' noise; None: the gust seed
    wind_model: str = WIND_MODEL  # how the gusts enter the drag: push | airspeed
    resend_period: float = 0.2  # s wall: lockstep re-sends the waiting state this often
    exit_delay: float = 0.5  # s wall between touchdown and exit (--exit-on-touchdown)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @property
    def sensor_seed(self) -> int:
        return self.seed if self.vehicle_seed is None else self.vehicle_seed
