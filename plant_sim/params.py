"""The vehicle's parameter table (MAVLink parameter protocol data, no I/O).

Integer parameters (flags, codes, counts, the seed, home in degE7, the system id) are marked
``integer``; the identity (:mod:`plant_sim.identity`) sends them as INT32 in PX4's bytewise
encoding, or (``generic``) every parameter as REAL32, exact up to 2^24.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from plant_sim.config import PlantConfig

WIND_CODES = {"none": 0, "uni": 1, "any": 2, "file": 3}
MAX_DISTANCE = 1.0e6  # m
MAX_SPEED = 1.0e4  # m/s
# Larger seeds are reported as -1: above this an int32's bytes can read as a float NaN,
# which a float32 round trip (pymavlink's packer) need not preserve.
MAX_REPORTED_SEED = 2**31 - 2**24


@dataclass
class Param:
    """One parameter: value, whether a PARAM_SET may change it, and its range."""

    name: str
    value: float
    writable: bool = False
    minimum: float = -math.inf
    maximum: float = math.inf
    doc: str = ""
    integer: bool = False  # INT32 on the wire (px4 identity)


class ParamTable:
    """Ordered parameters; the order gives ``param_index``."""

    def __init__(self, params: list[Param]):
        self._params = list(params)
        self._by_name = {p.name: p for p in self._params}

    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self):
        return iter(self._params)

    def index(self, name: str) -> int:
        return self._params.index(self._by_name[name])

    def by_index(self, index: int) -> Param | None:
        return self._params[index] if 0 <= index < len(self._params) else None

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def value(self, name: str) -> float:
        return self._by_name[name].value

    def try_set(self, name: str, value: float) -> str | None:
        """Set a parameter; returns None on success, else why it was refused."""
        param = self._by_name.get(name)
        if param is None:
            return f"unknown parameter {name}"
        if not param.writable:
            return f"{name} is read-only"
        if not math.isfinite(value) or not param.minimum <= value <= param.maximum:
            return f"{name}: {value:g} out of [{param.minimum:g}, {param.maximum:g}]"
        param.value = float(value)
        return None


def build_params(config: PlantConfig) -> ParamTable:
    """The parameters of a run: vehicle and scenario settings (read-only), and the
    few settings that can sensibly change during a run (writable)."""
    veh = config.vehicle
    ro = [
        Param("SIM_RATE", config.rate, doc="dynamics step rate (Hz)"),
        Param("MAV_SYS_ID", config.sysid, doc="MAVLink system id", integer=True),
        Param("SIM_LOCKSTEP", float(config.lockstep), doc="1 if lockstep", integer=True),
        Param("SIM_SPEEDUP", config.speedup, doc="real-time speed-up factor"),
        Param("SCN_WIND", WIND_CODES[config.wind_label], doc="0 none, 1 uni, 2 any, 3 file", integer=True),
        Param("SCN_SEED", config.seed if config.seed < MAX_REPORTED_SEED else -1,
              doc="gust seed (-1: too large for INT32)", integer=True),
        Param("SCN_GUSTS", config.gusts.t.size, doc="number of gust switches", integer=True),
        *[Param(f"SCN_R0_{a}", x, doc="initial position ENU (m)") for a, x in zip("XYZ", config.r0, strict=True)],
        *[Param(f"SCN_V0_{a}", x, doc="initial velocity ENU (m/s)") for a, x in zip("XYZ", config.v0, strict=True)],
        Param("VEH_MASS", veh.mass, doc="kg"),
        Param("VEH_CD", veh.cd, doc="drag coefficient"),
        Param("VEH_AREA_X", veh.area_x, doc="m^2"),
        Param("VEH_AREA_Y", veh.area_y, doc="m^2"),
        Param("VEH_AREA_Z", veh.area_z, doc="m^2"),
        Param("HOME_LAT", round(config.home[0] * 1e7), doc="degE7", integer=True),
        Param("HOME_LON", round(config.home[1] * 1e7), doc="degE7", integer=True),
        Param("HOME_ALT", config.home[2], doc="m AMSL"),
    ]
    rw = [
        Param("COM_OF_LOSS_T", config.loss_timeout, True, 0.01, 3600.0, "setpoint loss timeout (s)"),
        Param("COM_DISARM_LAND", config.disarm_land, True, -1.0, 20.0, "auto-disarm after touchdown (s), <= 0 = off"),
        Param("SYS_FAILURE_EN", float(config.failure_injection), True, 0.0, 1.0,
              "1: MAV_CMD_INJECT_FAILURE allowed (PX4's default 0)", integer=True),
        Param("THR_LIMIT", config.thrust_limit, True, 0.0, 1.0e4, "thrust limit (m/s^2), 0 = off"),
        # Bounded like the command line's --rf/--vf: the touchdown errors they make go out as float32.
        *[Param(f"TD_RF_{a}", x, True, -MAX_DISTANCE, MAX_DISTANCE, "target position ENU (m)")
          for a, x in zip("XYZ", config.r_f, strict=True)],
        *[Param(f"TD_VF_{a}", x, True, -MAX_SPEED, MAX_SPEED, "target velocity ENU (m/s)")
          for a, x in zip("XYZ", config.v_f, strict=True)],
    ]
    return ParamTable(rw + ro)
