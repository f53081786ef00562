"""Failure injection: MAV_CMD_INJECT_FAILURE as PX4 takes it, and the faults in flight.

The command (param1 ``FAILURE_UNIT``, param2 ``FAILURE_TYPE``, param3 the instance, 0 for
all) is refused with DENIED while the parameter ``SYS_FAILURE_EN`` is 0 (the default, as on
PX4), and for parameters that are not whole numbers, an instance other than 0 or 1 (the
vehicle has one of each unit), or a NaN, infinite or out-of-range param4/param5. It is
answered UNSUPPORTED for a unit or type the plant does not simulate and ACCEPTED for those it
does (:data:`plant_sim.faults.SUPPORTED`). Two parameters beyond PX4's: param4 the fault's
parameter (:data:`plant_sim.faults.PARAMETERS`; NaN or 0: the default) and param5 its
duration in s of scenario time (NaN or 0: until ``ok``). MAVSDK's failure plugin leaves both
NaN. A refused command changes nothing.

The scheduled faults (``plant-sim --faults FILE``) start here too, each frame, and every
start and end is said by STATUSTEXT (``Fault start: motor wrong 0.7``) and kept for the
touchdown event's ``faults``.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from mavguide.mavlink.dialect import mavlink
from mavguide.truth.laws import COAST, VECTOR, ThrustLaw
from plant_sim.actuator import Actuator
from plant_sim.faults import MOTOR, OFF, OK, SUPPORTED, TYPES, UNITS, Fault, FaultError, FaultState
from plant_sim.routing import Origin
from plant_sim.services.base import Service, as_int

log = logging.getLogger(__name__)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
WARNING = mavlink.MAV_SEVERITY_WARNING
OUTAGE_FRAMES = 500  # lockstep frames flown per loop turn while the offboard link is down


def _optional(x: float) -> float | None:
    """param4/param5: NaN and 0 mean "not given"; anything else is the value (checked later)."""
    return None if math.isnan(x) or x == 0.0 else x


class FailureService(Service):
    def __init__(self, vehicle) -> None:
        super().__init__(vehicle)
        self.faults = FaultState(vehicle.cfg.faults, vehicle.cfg.rate)
        self.reading: np.ndarray | None = None  # the frame's (r, v) as the faulty sensors report it
        self._healthy_engine: tuple[np.ndarray, float] | None = None
        self.engine_added = False  # the vehicle had no engine model: one was made for an engine fault
        self._outage = False  # lockstep: the offboard link went down and the vehicle flies on alone

    @property
    def commands(self):
        return {mavlink.MAV_CMD_INJECT_FAILURE: self.inject}

    @property
    def busy(self) -> bool:
        """Whether the per-frame hooks have anything to do."""
        return (not self.faults.idle or self.reading is not None or bool(self.faults.events)
                or self._healthy_engine is not None)

    @property
    def link_down(self) -> bool:
        return self.faults.link_down

    @property
    def flown(self) -> list[dict]:
        return self.faults.flown

    # ------------------------------------------------------------------ the command
    def inject(self, p, origin: Origin, wall: float):
        v = self.vehicle
        if not v.params.value("SYS_FAILURE_EN"):
            v.say(WARNING, "Failure injection disabled (SYS_FAILURE_EN 0)", "failure", wall)
            return DENIED, []
        unit, kind, instance = as_int(p[0]), as_int(p[1]), as_int(p[2])
        if unit is None or kind is None or instance not in (0, 1):
            return DENIED, []
        name, kind_name = UNITS.get(unit), TYPES.get(kind)
        if name not in SUPPORTED or kind_name is None or (kind_name != OK and kind_name not in SUPPORTED[name]):
            return UNSUPPORTED, []
        try:
            fault = Fault.make(name, kind_name, _optional(p[3]), _optional(p[4]))
        except FaultError as exc:
            v.say(WARNING, f"Failure refused: {exc}"[:50], "failure", wall)
            return DENIED, []
        self.faults.start(fault, max(v.scenario_time(), 0.0))
        self._announce()
        return ACCEPTED, []

    # ------------------------------------------------------------------ per frame
    def frame(self, wall: float) -> None:
        """A new frame: start and end faults, and read the sensors through the faults."""
        v = self.vehicle
        if v.flying:
            self.faults.advance(v.scenario_time(), float(v.r[2]))
        self._announce()
        r, v_ = v.raw_state()
        healthy = np.concatenate([r, v_])
        faulty = self.faults.read(healthy)
        self.reading = None if faulty is healthy else faulty

    def _announce(self) -> None:
        events, self.faults.events = self.faults.events, []
        for event in events:
            text = f"Fault {event['phase']}: {event['label']}"
            log.warning("%s (t=%.3f s)", text, event["start"] if event["phase"] == "start" else event["end"])
            self.vehicle.say(mavlink.MAV_SEVERITY_CRITICAL if event["phase"] == "start" else
                             mavlink.MAV_SEVERITY_NOTICE, text[:50])

    def latch(self, law: ThrustLaw | None) -> ThrustLaw | None:
        """The law of the step about to fly under the engine's fault (the engine model set for it)."""
        v, motor = self.vehicle, self.faults.kind(MOTOR)
        if law is None or law.kind != VECTOR:
            return ThrustLaw(COAST) if law is not None and motor == OFF else law  # no thrust to hold with
        if motor is not None and v.actuator is None:
            v.actuator, self.engine_added = Actuator(v.cfg.profile, v.cfg.rate), True
        if motor is not None and self._healthy_engine is None:
            assert v.actuator is not None
            self._healthy_engine = (v.actuator.gain, v.actuator.tau)
        if self._healthy_engine is not None:
            assert v.actuator is not None
            v.actuator.gain, v.actuator.tau = self.faults.engine(*self._healthy_engine, v.grid.dt)
            if motor is None:
                self._healthy_engine = None  # restored
        vector = self.faults.command(law.vector)
        return law if vector is law.vector else ThrustLaw(VECTOR, vector)

    @property
    def in_outage(self) -> bool:
        return self.link_down or self._outage

    def fly_outage(self, wall: float) -> None:
        """Lockstep with the offboard link down: nobody can answer the frame, so the vehicle flies
        on, on its last setpoint, with its own clock standing in for wall time (the setpoint-loss
        failsafe acts after COM_OF_LOSS_T of it); the link back, the frame it waits on is re-sent
        after a heartbeat and the landed state: what changed while nothing got through (the
        failsafe's mode) is news with that frame, not a second of wall time later, which in
        lockstep is tens of frames."""
        v = self.vehicle
        clock = wall
        for _ in range(OUTAGE_FRAMES):
            if not (self.link_down and v.flying):
                break
            self._outage = True
            clock += v.grid.dt
            v.advance(clock)
        if self._outage and not self.link_down:
            self._outage = False
            v.announce_state(wall)
