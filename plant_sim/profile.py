"""A vehicle profile: how the simulated vehicle differs from the ideal one the guidance models.

Every imperfection is off by default (:data:`IDEAL`), so the ideal vehicle flies
exactly as before. A profile is one draw of a vehicle: the signs of the errors
are fixed here, a campaign draws them. Fields (all finite numbers):

========================  =========  ==============================================
field                     default    meaning
========================  =========  ==============================================
``sigma_r``               0          white noise on the reported position, m per axis
``sigma_v``               0          white noise on the reported velocity, m/s per axis
``bias_walk_r``           0          random-walk bias of the position, m/sqrt(s) per axis
``bias_walk_v``           0          random-walk bias of the velocity, m/s/sqrt(s)
``sensor_delay_ms``       0          age of every reported state (ms of sim time)
``thrust_lag_ms``         0          first-order lag time constant of the thrust (ms, 0 or >= 1)
``thrust_delay_ms``       0          transport delay of the commanded thrust (ms)
``thrust_scale``          1          true thrust = scale x the bounded, lagged command
``misalignment_deg``      0          thrust tilted by this angle ...
``misalignment_az_deg``   0          ... towards this azimuth (deg from north, to east)
``thrust_min``            0          smallest specific thrust commanded, m/s^2
``thrust_max``            0          largest specific thrust commanded, m/s^2 (0: none)
``tilt_max_deg``          0          largest angle of the thrust from vertical (0: none)
``mass_factor``           1          true mass / nominal, in [0.1, 10]
``cd_factor``             1          true drag coefficient / nominal, in [0.1, 10]
``area_factor``           1          true areas / nominal (all three), in [0.1, 10]
========================  =========  ==============================================

The shipped presets are :data:`PRESETS` (``ideal``, ``realistic``, ``harsh`` of the
Falcon 9 first stage, and ``sih_quad``, PX4's SIH quadrotor); :func:`profile_from_dict`
checks a JSON object field by field. A profile describes the vehicle's errors and
bounds; the vehicle itself (mass, drag coefficient and areas) is the Falcon 9 unless
the preset names another in :data:`NOMINAL_VEHICLES` (:func:`nominal_vehicle`).

``sih_quad``: PX4 SITL's SIH quadrotor (airframe 10040). Its mass is ``SIH_MASS`` =
1 kg. Its bounds are PX4's limits of its own position control (:data:`SIH_PX4_PARAMS`,
read from the running PX4 by PARAM_REQUEST_READ: ``tools/px4_params.py``), through
:func:`sih_quad_bounds`: the specific thrust from ``g - MPC_ACC_DOWN_MAX`` to ``g +
MPC_ACC_UP_MAX``, tilted at most ``MPC_TILTMAX_AIR`` from vertical. SIH's drag is linear,
``SIH_KDV`` = 1 N/(m/s) (1 m/s^2 per m/s on 1 kg): not negligible, and not quadratic; the
plan takes areas of 0.02 m^2 (``C_D`` 1) and leaves the rest to the disturbance observer
(docs/px4.md says why).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from mavguide.model.vehicle import FALCON9, G0, Vehicle

__all__ = ["VehicleProfile", "FieldSpec", "FIELDS", "IDEAL", "PRESETS", "NOMINAL_VEHICLES", "SIH_QUAD",
           "nominal_vehicle", "profile_from_dict", "ProfileError", "SIH_PX4_PARAMS", "SIH_PARAMS", "sih_quad_bounds"]


#: Shortest lag time constant: each step is flown in pieces no longer than it.
MIN_LAG_MS = 1.0


class ProfileError(ValueError):
    """A profile value or file that cannot describe a vehicle."""


@dataclass(frozen=True)
class FieldSpec:
    """Range and meaning of one profile field (the command line's flags are made from these)."""

    name: str
    low: float
    high: float
    help: str
    open_low: bool = False
    why: str = ""  # why the range ends where it does, when that is not obvious


#: The nominal vehicle is the paper's Falcon 9 first stage; its mass, drag coefficient and areas stay
#: within a factor of 10 of it. Beyond, the drag-to-mass ratio is no rocket's, and the drag's time
#: constant falls below the truth integrator's substep (a mass factor of 1e-300 overflowed it).
FACTOR_RANGE = (0.1, 10.0)
_FACTOR_WHY = "a factor of 10 either way of the nominal vehicle: beyond it the drag-to-mass ratio is no rocket's"


FIELDS = (
    FieldSpec("sigma_r", 0.0, 1e3, "position noise, m per axis"),
    FieldSpec("sigma_v", 0.0, 1e2, "velocity noise, m/s per axis"),
    FieldSpec("bias_walk_r", 0.0, 1e2, "position bias random walk, m/sqrt(s) per axis"),
    FieldSpec("bias_walk_v", 0.0, 1e2, "velocity bias random walk, m/s/sqrt(s) per axis"),
    FieldSpec("sensor_delay_ms", 0.0, 10_000.0, "age of the reported state, ms"),
    FieldSpec("thrust_lag_ms", 0.0, 10_000.0, "thrust first-order lag time constant, ms"),
    FieldSpec("thrust_delay_ms", 0.0, 10_000.0, "thrust transport delay, ms"),
    FieldSpec("thrust_scale", 0.0, 10.0, "true / commanded thrust", open_low=True),
    FieldSpec("misalignment_deg", 0.0, 90.0, "thrust misalignment angle, deg"),
    FieldSpec("misalignment_az_deg", -360.0, 360.0, "azimuth the misalignment tilts to, deg from north"),
    FieldSpec("thrust_min", 0.0, 1e4, "minimum specific thrust, m/s^2"),
    FieldSpec("thrust_max", 0.0, 1e4, "maximum specific thrust, m/s^2 (0: none)"),
    FieldSpec("tilt_max_deg", 0.0, 180.0, "pointing limit from vertical, deg (0: none)"),
    FieldSpec("mass_factor", *FACTOR_RANGE, "true / nominal mass", why=_FACTOR_WHY),
    FieldSpec("cd_factor", *FACTOR_RANGE, "true / nominal drag coefficient", why=_FACTOR_WHY),
    FieldSpec("area_factor", *FACTOR_RANGE, "true / nominal areas", why=_FACTOR_WHY),
)
_SPECS = {spec.name: spec for spec in FIELDS}


@dataclass(frozen=True)
class VehicleProfile:
    """The vehicle's imperfections; see the module docstring for each field."""

    sigma_r: float = 0.0
    sigma_v: float = 0.0
    bias_walk_r: float = 0.0
    bias_walk_v: float = 0.0
    sensor_delay_ms: float = 0.0
    thrust_lag_ms: float = 0.0
    thrust_delay_ms: float = 0.0
    thrust_scale: float = 1.0
    misalignment_deg: float = 0.0
    misalignment_az_deg: float = 0.0
    thrust_min: float = 0.0
    thrust_max: float = 0.0
    tilt_max_deg: float = 0.0
    mass_factor: float = 1.0
    cd_factor: float = 1.0
    area_factor: float = 1.0

    def __post_init__(self):
        for spec in FIELDS:
            _check(spec, getattr(self, spec.name))
        if 0.0 < self.thrust_lag_ms < MIN_LAG_MS:
            raise ProfileError(f"thrust_lag_ms must be 0 (off) or >= {MIN_LAG_MS:g} ms, got {self.thrust_lag_ms:g}")
        if self.thrust_max and self.thrust_min > self.thrust_max:
            raise ProfileError(f"thrust_min {self.thrust_min:g} is above thrust_max {self.thrust_max:g}")

    @property
    def sensors_ideal(self) -> bool:
        return not (self.sigma_r or self.sigma_v or self.bias_walk_r or self.bias_walk_v or self.sensor_delay_ms)

    @property
    def bounded(self) -> bool:
        return bool(self.thrust_min or self.thrust_max or self.tilt_max_deg)

    @property
    def actuator_ideal(self) -> bool:
        return not (self.thrust_lag_ms or self.thrust_delay_ms or self.misalignment_deg or self.bounded
                    or self.thrust_scale != 1.0)

    def true_vehicle(self, nominal: Vehicle) -> Vehicle:
        """The vehicle flown: ``nominal`` with mass, drag coefficient and areas scaled."""
        if (self.mass_factor, self.cd_factor, self.area_factor) == (1.0, 1.0, 1.0):
            return nominal
        a = self.area_factor
        return Vehicle(nominal.mass * self.mass_factor, nominal.cd * self.cd_factor,
                       nominal.area_x * a, nominal.area_y * a, nominal.area_z * a)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    def replace(self, **changes: float) -> VehicleProfile:
        return dataclasses.replace(self, **changes)


def _check(spec: FieldSpec, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProfileError(f"{spec.name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ProfileError(f"{spec.name} must be finite, got {value!r}")
    if value < spec.low or (spec.open_low and value == spec.low) or value > spec.high:
        low = "(" if spec.open_low else "["
        why = f" ({spec.why})" if spec.why else ""
        raise ProfileError(f"{spec.name} must be in {low}{spec.low:g}, {spec.high:g}], got {value:g}{why}")


def profile_from_dict(data: Any, base: VehicleProfile | None = None) -> VehicleProfile:
    """A profile from a JSON object of fields (the rest from ``base``, default ideal)."""
    if not isinstance(data, dict):
        raise ProfileError("a profile is a JSON object of fields")
    unknown = sorted(str(key) for key in data if key not in _SPECS)
    if unknown:
        raise ProfileError(f"unknown profile field(s): {', '.join(unknown)[:200]}")
    for name, value in data.items():
        _check(_SPECS[name], value)
    return dataclasses.replace(base or IDEAL, **{name: float(value) for name, value in data.items()})


#: PX4's parameters behind ``sih_quad``, as the SIH build in docs/px4.md reports them (PARAM_REQUEST_READ).
SIH_PX4_PARAMS = {"MPC_ACC_UP_MAX": 4.0, "MPC_ACC_DOWN_MAX": 3.0, "MPC_ACC_HOR_MAX": 5.0, "MPC_TILTMAX_AIR": 45.0,
                  "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0, "MPC_THR_HOVER": 0.5, "MPC_LAND_SPEED": 0.7,
                  "SIH_MASS": 1.0, "SIH_KDV": 1.0, "SIH_T_MAX": 5.0}
SIH_PARAMS = tuple(SIH_PX4_PARAMS)


def sih_quad_bounds(params: dict[str, float]) -> dict[str, float]:
    """The plan's bounds from PX4's parameters: the specific thrust within its position control's
    vertical acceleration limits about hover, tilted at most MPC_TILTMAX_AIR."""
    return {"thrust_min": G0 - params["MPC_ACC_DOWN_MAX"], "thrust_max": G0 + params["MPC_ACC_UP_MAX"],
            "tilt_max_deg": params["MPC_TILTMAX_AIR"]}


IDEAL = VehicleProfile()
PRESETS = {
    "ideal": IDEAL,
    "realistic": VehicleProfile(sigma_r=0.1, sigma_v=0.05, sensor_delay_ms=20.0, thrust_lag_ms=50.0,
                                thrust_scale=1.02, mass_factor=1.03, cd_factor=1.10),
    # thrust_max: the open-loop plans of the paper's initial states peak at 19.2-24 m/s^2
    # (median 19.6, at the start); 21 binds early in about a quarter of them.
    "harsh": VehicleProfile(sigma_r=0.5, sigma_v=0.2, sensor_delay_ms=50.0, thrust_lag_ms=100.0,
                            thrust_scale=1.05, misalignment_deg=0.5, thrust_max=21.0, mass_factor=1.05,
                            cd_factor=1.20),
    "sih_quad": VehicleProfile(**sih_quad_bounds(SIH_PX4_PARAMS)),
}


#: PX4's SIH quadrotor (module docstring).
SIH_QUAD = Vehicle(mass=1.0, cd=1.0, area_x=0.02, area_y=0.02, area_z=0.02)
#: The vehicle of each preset that is not the Falcon 9.
NOMINAL_VEHICLES = {"sih_quad": SIH_QUAD}


def nominal_vehicle(profile_name: str) -> Vehicle:
    """The vehicle a profile (a preset's name, or a file: the Falcon 9) describes."""
    return NOMINAL_VEHICLES.get(profile_name, FALCON9)
