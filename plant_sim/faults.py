"""Faults on demand: PX4's failure units and types, what each does to the vehicle, the schedule.

Pure numerics and data, no I/O. A fault is a failure unit (PX4's ``failure`` command
names, MAVLink's ``FAILURE_UNIT``) and a failure type (``FAILURE_TYPE``); the plant
implements those a landing depends on (:data:`SUPPORTED`):

- ``gps`` (the horizontal position and the velocity of every state message):
  ``off`` (reported as NaN), ``stuck`` (frozen at the onset's reading), ``wrong``
  (a bias of ``parameter`` m to the east), ``delayed`` (``parameter`` s late; the
  onset's reading is repeated until the delayed one exists);
- ``baro`` (the altitude): ``off`` (NaN), ``stuck``, ``wrong`` (``parameter`` m up);
- ``motor`` (the engine): ``off`` (no thrust), ``wrong`` (the thrust scaled by
  ``parameter``), ``stuck`` (the command frozen at the onset's), ``slow`` (the lag's
  time constant multiplied by ``parameter``; an engine without lag gets one step's);
- ``mavlink_signal`` (the offboard link): ``off``, every datagram dropped both ways.

Type ``ok`` clears the unit's fault. A fault lasts ``duration`` s of scenario time,
or until cleared. A schedule (:func:`parse_schedule`, ``plant-sim --faults FILE``) is
a JSON list of faults with their onset: ``at_t`` (scenario time, s) or ``at_altitude``
(the first frame at or below that height, m).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mavguide.mavlink.dialect import mavlink

__all__ = ["Fault", "FaultError", "Scheduled", "FaultState", "parse_schedule", "schedule_label", "SUPPORTED",
           "UNITS", "TYPES"]

GPS, BARO, MOTOR, LINK = "gps", "baro", "motor", "mavlink_signal"
OK, OFF, STUCK, WRONG, SLOW, DELAYED = "ok", "off", "stuck", "wrong", "slow", "delayed"

#: MAVLink FAILURE_UNIT -> PX4's name of the unit (the ``failure`` command's).
UNITS = {
    mavlink.FAILURE_UNIT_SENSOR_GYRO: "gyro", mavlink.FAILURE_UNIT_SENSOR_ACCEL: "accel",
    mavlink.FAILURE_UNIT_SENSOR_MAG: "mag", mavlink.FAILURE_UNIT_SENSOR_BARO: BARO,
    mavlink.FAILURE_UNIT_SENSOR_GPS: GPS, mavlink.FAILURE_UNIT_SENSOR_OPTICAL_FLOW: "optical_flow",
    mavlink.FAILURE_UNIT_SENSOR_VIO: "vio", mavlink.FAILURE_UNIT_SENSOR_DISTANCE_SENSOR: "distance_sensor",
    mavlink.FAILURE_UNIT_SENSOR_AIRSPEED: "airspeed", mavlink.FAILURE_UNIT_SYSTEM_BATTERY: "battery",
    mavlink.FAILURE_UNIT_SYSTEM_MOTOR: MOTOR, mavlink.FAILURE_UNIT_SYSTEM_SERVO: "servo",
    mavlink.FAILURE_UNIT_SYSTEM_AVOIDANCE: "avoidance", mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL: "rc_signal",
    mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: LINK,
}
#: MAVLink FAILURE_TYPE -> name.
TYPES = {
    mavlink.FAILURE_TYPE_OK: OK, mavlink.FAILURE_TYPE_OFF: OFF, mavlink.FAILURE_TYPE_STUCK: STUCK,
    mavlink.FAILURE_TYPE_GARBAGE: "garbage", mavlink.FAILURE_TYPE_WRONG: WRONG, mavlink.FAILURE_TYPE_SLOW: SLOW,
    mavlink.FAILURE_TYPE_DELAYED: DELAYED, mavlink.FAILURE_TYPE_INTERMITTENT: "intermittent",
}
SUPPORTED = {GPS: (OFF, STUCK, WRONG, DELAYED), BARO: (OFF, STUCK, WRONG), MOTOR: (OFF, WRONG, STUCK, SLOW),
             LINK: (OFF,)}
MAX_DURATION = 3600.0  # s
MAX_ONSET_TIME = 1.0e6  # s
MAX_ONSET_ALTITUDE = 1.0e5  # m


@dataclass(frozen=True)
class Knob:
    """The parameter of a fault type: its default and range, and what it means."""

    default: float
    low: float
    high: float
    meaning: str


PARAMETERS = {
    (GPS, WRONG): Knob(20.0, -1.0e4, 1.0e4, "position bias east (m)"),
    (GPS, DELAYED): Knob(0.5, 0.0, 10.0, "delay (s)"),
    (BARO, WRONG): Knob(50.0, -1.0e4, 1.0e4, "altitude bias (m)"),
    (MOTOR, WRONG): Knob(0.7, 0.0, 2.0, "thrust scale"),
    (MOTOR, SLOW): Knob(5.0, 1.0, 100.0, "lag factor"),
}


class FaultError(ValueError):
    """A fault or schedule that cannot be flown (one-line reason)."""


@dataclass(frozen=True)
class Fault:
    """One fault: unit, type, its parameter (resolved to the default) and how long it lasts (None: until
    cleared)."""

    unit: str
    kind: str
    parameter: float | None = None
    duration: float | None = None

    @classmethod
    def make(cls, unit: str, kind: str, parameter: float | None = None, duration: float | None = None) -> Fault:
        """A checked fault; raises :class:`FaultError` naming what is wrong."""
        if unit not in SUPPORTED:
            raise FaultError(f"unit {unit!r} not simulated (one of {', '.join(SUPPORTED)})")
        if kind != OK and kind not in SUPPORTED[unit]:
            raise FaultError(f"{unit} {kind!r} not simulated ({unit}: {', '.join(SUPPORTED[unit])})")
        knob = PARAMETERS.get((unit, kind))
        if knob is None:
            if parameter is not None:
                raise FaultError(f"{unit} {kind} takes no parameter")
        elif parameter is None:
            parameter = knob.default
        elif not (math.isfinite(parameter) and knob.low <= parameter <= knob.high):
            raise FaultError(f"{unit} {kind}: {knob.meaning} {parameter:g} out of [{knob.low:g}, {knob.high:g}]")
        if duration is not None and not (math.isfinite(duration) and 0.0 < duration <= MAX_DURATION):
            raise FaultError(f"{unit} {kind}: duration {duration:g} s out of (0, {MAX_DURATION:g}]")
        return cls(unit, kind, None if parameter is None else float(parameter),
                   None if duration is None else float(duration))

    @property
    def label(self) -> str:
        """``motor wrong 0.7 2s``: what flew, short enough for a STATUSTEXT and a table cell."""
        text = f"{self.unit} {self.kind}"
        if self.parameter is not None:
            text += f" {self.parameter:g}"
        return text + (f" {self.duration:g}s" if self.duration is not None else "")

    def as_dict(self) -> dict:
        return {"unit": self.unit, "type": self.kind, "parameter": self.parameter, "duration": self.duration}


@dataclass(frozen=True)
class Scheduled:
    """A fault and its onset: scenario time ``at_t`` or the altitude ``at_altitude`` (one of them)."""

    fault: Fault
    at_t: float | None = None
    at_altitude: float | None = None

    def due(self, t: float, altitude: float) -> bool:
        if self.at_t is not None:
            return t >= self.at_t - 1e-9
        assert self.at_altitude is not None
        return altitude <= self.at_altitude

    def as_dict(self) -> dict:
        onset = {"at_t": self.at_t} if self.at_t is not None else {"at_altitude": self.at_altitude}
        return {**self.fault.as_dict(), **onset}


def schedule_label(schedule: tuple[Scheduled, ...]) -> str:
    """``motor wrong 0.7 @3000m + gps off 5s @t10``; ``none`` for an empty schedule."""
    parts = [f"{s.fault.label} @" + (f"t{s.at_t:g}" if s.at_t is not None else f"{s.at_altitude:g}m")
             for s in schedule]
    return " + ".join(parts) or "none"


ENTRY_KEYS = {"unit", "type", "parameter", "duration", "at_t", "at_altitude"}


def _number(entry: dict, key: str, where: str) -> float | None:
    value = entry.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FaultError(f"{where}: {key} must be a finite number (got {value!r})")
    return float(value)


def parse_schedule(data) -> tuple[Scheduled, ...]:
    """A fault schedule from its JSON value: a list of ``{"unit", "type", "at_t" | "at_altitude",
    "duration"?, "parameter"?}``; raises :class:`FaultError`."""
    if not isinstance(data, list):
        raise FaultError("a fault schedule is a JSON list of faults")
    out = []
    for i, entry in enumerate(data):
        where = f"fault {i}"
        if not isinstance(entry, dict):
            raise FaultError(f"{where}: not a JSON object")
        unknown = sorted(set(entry) - ENTRY_KEYS)
        if unknown:
            raise FaultError(f"{where}: unknown key {unknown[0]!r} (keys: {', '.join(sorted(ENTRY_KEYS))})")
        unit, kind = entry.get("unit"), entry.get("type")
        if not isinstance(unit, str) or not isinstance(kind, str):
            raise FaultError(f"{where}: needs \"unit\" and \"type\" strings")
        if kind == OK:
            raise FaultError(f"{where}: type ok clears a fault; give the fault a duration instead")
        at_t, at_alt = _number(entry, "at_t", where), _number(entry, "at_altitude", where)
        if (at_t is None) == (at_alt is None):
            raise FaultError(f"{where}: give exactly one onset, at_t (s) or at_altitude (m)")
        if at_t is not None and not 0.0 <= at_t <= MAX_ONSET_TIME:
            raise FaultError(f"{where}: at_t {at_t:g} out of [0, {MAX_ONSET_TIME:g}] s")
        if at_alt is not None and not 0.0 <= at_alt <= MAX_ONSET_ALTITUDE:
            raise FaultError(f"{where}: at_altitude {at_alt:g} out of [0, {MAX_ONSET_ALTITUDE:g}] m")
        parameter, duration = _number(entry, "parameter", where), _number(entry, "duration", where)
        try:
            fault = Fault.make(unit, kind, parameter, duration)
        except FaultError as exc:
            raise FaultError(f"{where}: {exc}") from None
        out.append(Scheduled(fault, at_t, at_alt))
    return tuple(out)


# ---------------------------------------------------------------------- the faults in force
GPS_PARTS = np.array([True, True, False, True, True, True])  # of (r, v): x, y and the velocity
BARO_PARTS = np.array([False, False, True, False, False, False])  # the altitude


@dataclass
class Active:
    """A fault in force: since when (scenario time), until when, and what it holds."""

    fault: Fault
    start: float
    end: float | None
    held: np.ndarray | None = None  # stuck: the frozen reading or command
    line: deque | None = None  # delayed: the readings on their way


class FaultState:
    """The schedule still to come, the faults in force and the record of what flew.

    ``events`` collects ``{"event": "fault", "phase": "start" | "end", ...}`` for the vehicle to
    announce (it empties the list).
    """

    def __init__(self, schedule: tuple[Scheduled, ...], rate: float):
        self.pending = list(schedule)
        self.active: dict[str, Active] = {}
        self.flown: list[dict] = []
        self.events: list[dict] = []
        self.rate = rate

    @property
    def idle(self) -> bool:
        """Nothing to do per step: no fault in force and none to come."""
        return not self.active and not self.pending

    def start(self, fault: Fault, t: float) -> None:
        """Put ``fault`` in force at scenario time ``t`` (``ok`` clears its unit); a fault of a unit
        already faulty replaces it."""
        if fault.unit in self.active:
            self.stop(fault.unit, t)
        if fault.kind == OK:
            return
        end = None if fault.duration is None else t + fault.duration
        self.active[fault.unit] = Active(fault, t, end)
        record = {**fault.as_dict(), "start": t, "end": None}
        self.flown.append(record)
        self.events.append({"event": "fault", "phase": "start", "label": fault.label, **record})

    def stop(self, unit: str, t: float) -> None:
        active = self.active.pop(unit, None)
        if active is None:
            return
        for record in reversed(self.flown):
            if record["unit"] == unit and record["end"] is None:
                record["end"] = t
                break
        self.events.append({"event": "fault", "phase": "end", "label": active.fault.label,
                            **active.fault.as_dict(), "start": active.start, "end": t})

    def advance(self, t: float, altitude: float) -> None:
        """At a new frame: end the faults whose time is up, start the scheduled ones now due."""
        for unit, active in list(self.active.items()):
            if active.end is not None and t >= active.end - 1e-9:
                self.stop(unit, t)
        due = [s for s in self.pending if s.due(t, altitude)]
        for scheduled in due:
            self.pending.remove(scheduled)
            self.start(scheduled.fault, t)

    def kind(self, unit: str) -> str | None:
        active = self.active.get(unit)
        return None if active is None else active.fault.kind

    @property
    def link_down(self) -> bool:
        return LINK in self.active

    # ------------------------------------------------------------------ sensors
    def read(self, reading: np.ndarray) -> np.ndarray:
        """The reported ``(r, v)`` (6 numbers) of a frame under the sensor faults; call once per frame."""
        out = reading
        for unit, parts in ((GPS, GPS_PARTS), (BARO, BARO_PARTS)):
            active = self.active.get(unit)
            if active is not None:
                out = self._sensor(active, out, parts)
        return out

    def _sensor(self, active: Active, reading: np.ndarray, parts: np.ndarray) -> np.ndarray:
        kind, out = active.fault.kind, reading.copy()
        if kind == OFF:
            out[parts] = math.nan
        elif kind == STUCK:
            if active.held is None:
                active.held = reading[parts].copy()
            out[parts] = active.held
        elif kind == WRONG:
            assert active.fault.parameter is not None
            out[0 if parts[0] else 2] += active.fault.parameter
        elif kind == DELAYED:
            assert active.fault.parameter is not None
            if active.line is None:
                frames = int(round(active.fault.parameter * self.rate))
                active.line = deque([reading[parts].copy()] * (frames + 1), maxlen=frames + 1)
            active.line.append(reading[parts].copy())
            out[parts] = active.line[0]
        return out

    # ------------------------------------------------------------------ engine
    def command(self, vector: np.ndarray) -> np.ndarray:
        """The thrust command the engine takes (``stuck``: the onset's)."""
        active = self.active.get(MOTOR)
        if active is None or active.fault.kind != STUCK:
            return vector
        if active.held is None:
            active.held = np.array(vector, dtype=float)
        return active.held

    def engine(self, gain: np.ndarray, tau: float, dt: float) -> tuple[np.ndarray, float]:
        """The engine's gain and lag time constant under its fault (``gain``, ``tau`` those of the
        healthy engine)."""
        active = self.active.get(MOTOR)
        kind = None if active is None else active.fault.kind
        if kind == OFF:
            return 0.0 * gain, tau
        if active is None or kind not in (WRONG, SLOW):
            return gain, tau
        assert active.fault.parameter is not None
        if kind == WRONG:
            return active.fault.parameter * gain, tau
        return gain, active.fault.parameter * max(tau, dt)
