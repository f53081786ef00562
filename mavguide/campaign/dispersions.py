"""What a campaign disperses, and the draw of run ``k``.

A dispersions file is a JSON object; every key is optional (defaults below):

=================  ==============================  =============================================
key                default                         meaning
=================  ==============================  =============================================
``r0_low``         ``[-1000, -1000, 8000]``        initial position box, ENU m (the paper's)
``r0_high``        ``[1000, 1000, 10000]``
``v0_low``         ``[-100, -100, -500]``          initial velocity box, ENU m/s (the paper's)
``v0_high``        ``[100, 100, -300]``
``wind``           ``"any"``                       gust scenario: none, uni, any (unknown to the node)
``wind_model``     ``"airspeed"``                  how the gusts enter the drag (plant and node)
``vehicle``        the nominal vehicle below       the vehicle's nominal profile: a preset name or
                                                   an object of profile fields (docs/plant_sim.md);
                                                   the node is told it, the errors are drawn about it
``spread``         the spreads below               1-sigma Gaussian error per profile field, added
                                                   to the nominal value for the plant only
``faults``         ``[]``                          fault cases swept: a list of fault schedules
                                                   (``plant-sim --faults``, docs/plant_sim.md); run
                                                   ``k`` flies case ``k mod len(faults)``, ``[]`` none
=================  ==============================  =============================================

The default nominal vehicle is the ``realistic`` preset's sensors and engine
(``sigma_r`` 0.1 m, ``sigma_v`` 0.05 m/s, ``sensor_delay_ms`` 20, ``thrust_lag_ms``
50) with exact mass, drag and thrust; the default spreads are ``mass_factor``
0.03, ``cd_factor`` 0.10, ``thrust_scale`` 0.02, ``sensor_delay_ms`` 5 and
``thrust_lag_ms`` 10. A drawn value is clipped into its field's range (a drawn
lag is at least 1 ms).

Run ``k`` of seed ``S`` draws, from ``numpy.random.default_rng([S, k])`` and in
this order: ``r0`` and ``v0`` (uniform in the boxes), the gust seed, the sensor
noise seed, then one standard normal per field with a spread, in the order of
:data:`plant_sim.profile.FIELDS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavguide.defaults import GUST_SCENARIOS, PAPER_R0_HIGH, PAPER_R0_LOW, PAPER_V0_HIGH, PAPER_V0_LOW, WIND_MODEL
from mavguide.model.perturbation import WIND_MODELS
from plant_sim.faults import FaultError, Scheduled, parse_schedule, schedule_label
from plant_sim.profile import FIELDS, MIN_LAG_MS, PRESETS, ProfileError, VehicleProfile, profile_from_dict

__all__ = ["DEFAULT_NOMINAL", "DEFAULT_SPREAD", "DispersionError", "Dispersions", "RunInputs", "draw_run",
           "dispersions_from_dict"]

DEFAULT_NOMINAL = VehicleProfile(sigma_r=0.1, sigma_v=0.05, sensor_delay_ms=20.0, thrust_lag_ms=50.0)
DEFAULT_SPREAD = {"mass_factor": 0.03, "cd_factor": 0.10, "thrust_scale": 0.02, "sensor_delay_ms": 5.0,
                  "thrust_lag_ms": 10.0}
#: Largest seed the plant takes (it records seeds in 64 bits).
MAX_SEED = 2**63 - 1
#: Positions and speeds the plant accepts (m from the pad, m/s) and the ISA model's ceiling (m).
MAX_DISTANCE, MAX_SPEED, MAX_ALTITUDE = 1e6, 1e4, 11_000.0
_SPECS = {spec.name: spec for spec in FIELDS}
KEYS = ("r0_low", "r0_high", "v0_low", "v0_high", "wind", "wind_model", "vehicle", "spread", "faults")


class DispersionError(ValueError):
    """A dispersions file that cannot describe a campaign (a one-line message)."""


@dataclass(frozen=True)
class Dispersions:
    """The campaign's random inputs; see the module docstring."""

    r0_low: tuple[float, float, float] = PAPER_R0_LOW
    r0_high: tuple[float, float, float] = PAPER_R0_HIGH
    v0_low: tuple[float, float, float] = PAPER_V0_LOW
    v0_high: tuple[float, float, float] = PAPER_V0_HIGH
    wind: str = "any"
    wind_model: str = WIND_MODEL
    vehicle: VehicleProfile = DEFAULT_NOMINAL
    spread: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_SPREAD))
    faults: tuple[tuple[Scheduled, ...], ...] = ()  # the fault cases swept

    def to_json(self) -> dict[str, Any]:
        return {"r0_low": list(self.r0_low), "r0_high": list(self.r0_high), "v0_low": list(self.v0_low),
                "v0_high": list(self.v0_high), "wind": self.wind, "wind_model": self.wind_model,
                "vehicle": self.vehicle.to_dict(), "spread": dict(sorted(self.spread.items())),
                "faults": [[s.as_dict() for s in case] for case in self.faults]}


@dataclass(frozen=True)
class RunInputs:
    """Everything run ``run`` flies with: written beside its result, enough to fly it again."""

    run: int
    r0: tuple[float, float, float]
    v0: tuple[float, float, float]
    wind: str
    wind_model: str
    gust_seed: int
    vehicle_seed: int
    vehicle: dict[str, float]  # the drawn vehicle, for the plant
    nominal: dict[str, float]  # what the node is told
    faults: tuple[dict[str, Any], ...] = ()  # the fault schedule flown (plant-sim --faults)

    @property
    def fault(self) -> str:
        """Which fault flew (the result row's ``fault``)."""
        return schedule_label(parse_schedule([_entry(f) for f in self.faults]))

    def to_json(self) -> dict[str, Any]:
        return {"run": self.run, "r0": list(self.r0), "v0": list(self.v0), "wind": self.wind,
                "wind_model": self.wind_model, "gust_seed": self.gust_seed, "vehicle_seed": self.vehicle_seed,
                "vehicle": dict(self.vehicle), "nominal": dict(self.nominal), "faults": [dict(f) for f in self.faults]}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunInputs:
        return cls(run=int(data["run"]), r0=_triple(data["r0"]), v0=_triple(data["v0"]), wind=str(data["wind"]),
                   wind_model=str(data["wind_model"]), gust_seed=int(data["gust_seed"]),
                   vehicle_seed=int(data["vehicle_seed"]), vehicle=dict(data["vehicle"]),
                   nominal=dict(data["nominal"]), faults=tuple(dict(f) for f in data.get("faults", ())))


def _entry(record: dict[str, Any]) -> dict[str, Any]:
    """A fault's JSON record without its empty fields (the schedule's entry)."""
    return {key: value for key, value in record.items() if value is not None}


def _triple(values) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return x, y, z


def draw_run(d: Dispersions, seed: int, k: int) -> RunInputs:
    """The inputs of run ``k``: everything from ``default_rng([seed, k])``."""
    rng = np.random.default_rng([seed, k])
    r0 = _triple(rng.uniform(d.r0_low, d.r0_high))
    v0 = _triple(rng.uniform(d.v0_low, d.v0_high))
    gust_seed, vehicle_seed = (int(s) for s in rng.integers(0, MAX_SEED, size=2))
    drawn = {}
    for spec in FIELDS:
        sigma = d.spread.get(spec.name, 0.0)
        if sigma > 0.0:
            value = getattr(d.vehicle, spec.name) + sigma * float(rng.standard_normal())
            low = MIN_LAG_MS if spec.name == "thrust_lag_ms" else spec.low
            # An open lower bound (a factor) stays strictly above it.
            drawn[spec.name] = min(max(value, low if not spec.open_low else max(low, 1e-3)), spec.high)
    vehicle = d.vehicle.replace(**drawn)
    faults = tuple(s.as_dict() for s in d.faults[k % len(d.faults)]) if d.faults else ()
    return RunInputs(run=k, r0=r0, v0=v0, wind=d.wind, wind_model=d.wind_model, gust_seed=gust_seed,
                     vehicle_seed=vehicle_seed, vehicle=vehicle.to_dict(), nominal=d.vehicle.to_dict(), faults=faults)


def dispersions_from_dict(data: Any) -> Dispersions:
    """Dispersions from a JSON object (missing keys take the defaults); :class:`DispersionError` if bad."""
    if not isinstance(data, dict):
        raise DispersionError("the dispersions are a JSON object")
    unknown = sorted(str(key) for key in data if key not in KEYS)
    if unknown:
        raise DispersionError(f"unknown key(s) {', '.join(unknown)[:200]} (known: {', '.join(KEYS)})")
    base = Dispersions()
    boxes = {name: _vector(name, data.get(name, getattr(base, name)), MAX_SPEED if name[0] == "v" else MAX_DISTANCE)
             for name in ("r0_low", "r0_high", "v0_low", "v0_high")}
    for which in ("r0", "v0"):
        low, high = boxes[f"{which}_low"], boxes[f"{which}_high"]
        if any(lo > hi for lo, hi in zip(low, high, strict=True)):
            raise DispersionError(f"{which}_low {list(low)} is above {which}_high {list(high)}")
    if boxes["r0_low"][2] <= 0.0 or boxes["r0_high"][2] > MAX_ALTITUDE:
        raise DispersionError(f"the initial altitudes must be in (0, {MAX_ALTITUDE:g}] m (the ISA troposphere)")
    wind = data.get("wind", base.wind)
    if wind not in GUST_SCENARIOS:
        raise DispersionError(f"wind must be one of {', '.join(GUST_SCENARIOS)}, got {wind!r}")
    wind_model = data.get("wind_model", base.wind_model)
    if wind_model not in WIND_MODELS:
        raise DispersionError(f"wind_model must be one of {', '.join(WIND_MODELS)}, got {wind_model!r}")
    vehicle = _vehicle(data.get("vehicle", base.vehicle))
    spread = _spread(data.get("spread", base.spread))
    return Dispersions(r0_low=boxes["r0_low"], r0_high=boxes["r0_high"], v0_low=boxes["v0_low"],
                       v0_high=boxes["v0_high"], wind=wind, wind_model=wind_model, vehicle=vehicle, spread=spread,
                       faults=_fault_cases(data.get("faults", [])))


def _fault_cases(value: Any) -> tuple[tuple[Scheduled, ...], ...]:
    if not isinstance(value, list):
        raise DispersionError("faults must be a list of fault schedules (each a list of faults)")
    cases = []
    for i, case in enumerate(value):
        try:
            cases.append(parse_schedule(case))
        except FaultError as exc:
            raise DispersionError(f"faults case {i}: {exc}") from None
    return tuple(cases)


def _vector(name: str, value: Any, bound: float) -> tuple[float, float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 3 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and abs(v) <= bound
        for v in value)
    if not ok:
        raise DispersionError(f"{name} must be 3 finite numbers within +-{bound:g}, got {value!r}"[:300])
    return _triple(value)


def _vehicle(value: Any) -> VehicleProfile:
    if isinstance(value, VehicleProfile):
        return value
    if isinstance(value, str):
        if value not in PRESETS:
            raise DispersionError(f"vehicle: unknown preset {value!r} (choose from {', '.join(PRESETS)})")
        return PRESETS[value]
    try:
        return profile_from_dict(value)
    except ProfileError as exc:
        raise DispersionError(f"vehicle: {exc}") from None


def _spread(value: Any) -> dict[str, float]:
    if not isinstance(value, dict):
        raise DispersionError("spread must be an object of profile fields and their standard deviations")
    unknown = sorted(str(key) for key in value if key not in _SPECS)
    if unknown:
        raise DispersionError(f"spread: unknown profile field(s) {', '.join(unknown)[:200]}")
    out = {}
    for name, sigma in value.items():
        spec = _SPECS[name]
        width = spec.high - spec.low
        if isinstance(sigma, bool) or not isinstance(sigma, int | float) or not math.isfinite(sigma) \
                or not 0.0 <= sigma <= width:
            raise DispersionError(f"spread: {name} must be a standard deviation in [0, {width:g}], got {sigma!r}")
        out[name] = float(sigma)
    return out
