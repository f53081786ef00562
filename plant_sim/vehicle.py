"""The simulated autopilot: its state and its stepping.

:class:`PlantVehicle` is the MAVLink state machine around :mod:`mavguide.truth.dynamics`.
It never touches a socket: decoded messages come in through :meth:`handle` with
their :class:`~plant_sim.routing.Origin`, and everything to send is queued as
:class:`~plant_sim.routing.Outgoing` for the event loop (:mod:`plant_sim.app`) to
deliver. All timing decisions use the two clocks it is given: the sim frame
counter (``k``) and the wall time passed in. What each message does is the
business of one microservice in :mod:`plant_sim.services` (commands, action,
offboard, telemetry, parameters, missions, FTP, time sync, heartbeat).

Phases: ``pre`` (initial state held, sim time runs), ``flight`` (from the first
step flown armed in offboard: scenario t = 0), ``landed`` (touchdown) and ``lost``
(the state left the model's range or the integrator failed).
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np

from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
from mavguide.model.frames import setpoint_ned_to_thrust_enu
from mavguide.truth.dynamics import COAST, HOLD, VECTOR, Dynamics, ThrustLaw, touchdown_errors
from plant_sim import messages as mk
from plant_sim import streams as st
from plant_sim.actuator import Actuator
from plant_sim.clock import StepGrid
from plant_sim.config import COMPID, Address, PlantConfig
from plant_sim.identity import IDENTITIES
from plant_sim.kernels import KernelLoad, StartError
from plant_sim.params import MAX_DISTANCE, MAX_SPEED, build_params
from plant_sim.routing import Origin, Outgoing, for_me
from plant_sim.sensors import Sensors
from plant_sim.services import (
    ActionService,
    CommandService,
    FailureService,
    FtpService,
    HeartbeatService,
    MissionService,
    OffboardService,
    ParamService,
    TelemetryService,
    TimesyncService,
)
from plant_sim.setpoints import SetpointMonitor
from plant_sim.state import VehicleState

log = logging.getLogger("plant_sim.vehicle")

PRE, FLIGHT, LANDED, LOST = "pre", "flight", "landed", "lost"
LINKS = ("gcs", "offboard")
MAX_ALTITUDE = 40_000.0  # m; the ISA troposphere formula breaks down above ~44 km
#: Beyond these the vehicle is lost: the flat Earth of its position messages, the float32 of
#: LOCAL_POSITION_NED and the touchdown errors hold them (they are where it may start, x10 in speed).
MAX_RANGE = MAX_DISTANCE  # m from the pad, per horizontal axis
MAX_FLIGHT_SPEED = 10.0 * MAX_SPEED  # m/s per axis
STATUSTEXT_PERIOD = 1.0  # s wall, per reason
UP = np.array([0.0, 0.0, 1.0])

SIM_ORDER = [  # order inside a frame: the offboard state (ODOMETRY, scen_t, LOCAL_POSITION_NED) last
    st.ATTITUDE, st.ATTITUDE_QUATERNION, st.GLOBAL_POSITION_INT, st.GPS_RAW_INT, st.EXTENDED_SYS_STATE,
    st.TIMESYNC, st.ODOMETRY, st.NAMED_VALUE_FLOAT, st.LOCAL_POSITION_NED,
]
STATE_ORDER = [st.ODOMETRY, st.NAMED_VALUE_FLOAT, st.LOCAL_POSITION_NED]  # what a lockstep re-send repeats


def in_model_range(r: np.ndarray, v: np.ndarray) -> bool:
    """Whether the state is one the models and the messages hold (finite, below the ISA ceiling, ...).

    On plain floats: it runs every step, and six comparisons cost less than five array reductions
    (a NaN fails every comparison, an infinity the bounds).
    """
    x, y, z = r.tolist()
    return (abs(x) <= MAX_RANGE and abs(y) <= MAX_RANGE and -math.inf < z <= MAX_ALTITUDE
            and all(abs(c) <= MAX_FLIGHT_SPEED for c in v.tolist()))


def _brief(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{value:.3g}" for value in x) + "]"


class PlantVehicle:
    """The vehicle's MAVLink state and its true dynamics.

    Parameters
    ----------
    config : PlantConfig
    on_touchdown : callable, optional
        Called once with the touchdown event dictionary.
    link_stats : callable, optional
        Returns ``(malformed, unknown)`` datagram counts for SYS_STATUS.
    """

    def __init__(self, config: PlantConfig, on_touchdown: Callable[[dict], None] | None = None,
                 link_stats: Callable[[], tuple[int, int]] | None = None):
        self.cfg = config
        self.grid = StepGrid(config.rate)
        self.identity = IDENTITIES[config.autopilot]
        self.params = build_params(config)
        profile = config.profile
        self.dyn = Dynamics(profile.true_vehicle(config.vehicle), config.gusts, config.thrust_limit or None,
                            wind_model=config.wind_model)
        # The imperfect parts exist only when the profile asks for them: the ideal vehicle flies the old path.
        self.actuator = None if profile.actuator_ideal else Actuator(profile, config.rate)
        self.sensors = None if profile.sensors_ideal else Sensors(profile, config.rate, config.sensor_seed,
                                                                  config.r0, config.v0)
        # The compiled step, loaded in the background once the first frame is out (the app starts
        # it); kernels.wait() raises StartError if the initial state does not integrate.
        self.kernels = KernelLoad(self.dyn, config.r0, config.v0)
        #: the streams of each link the run has (no ground-station link: none of its streams built)
        self.streams = {link: st.StreamSet(st.link_defaults(link, config.standard_only)) for link in LINKS
                        if link != "gcs" or config.gcs is not None}
        self.on_touchdown = on_touchdown or (lambda event: None)
        self.link_stats = link_stats or (lambda: (0, 0))
        self.k = 0
        self.k0: int | None = None
        self.r = np.array(config.r0, dtype=float)
        self.v = np.array(config.v0, dtype=float)
        self.phase = PRE
        self.state = VehicleState()  # what the services change
        self.held_ms: int | None = None  # ... of the setpoint held over the step just flown
        self.td_report: dict[str, float] = {}  # the touchdown report, repeated in every later frame
        self.monitor = SetpointMonitor()
        self.law: ThrustLaw | None = None
        self.thrust_dir = UP.copy()
        self.clipping = False  # the last step flown was clipped (thr_clip)
        self.limit_clipping = False  # ... by the thrust limit
        self.bound_said = False
        self.command_clipped = False  # the latched command was out of the profile's bounds
        self.saturated_steps = 0  # steps flown with a clipped command or thrust
        self.t_end: float | None = None  # scenario time of touchdown (or loss)
        self.landed_at: tuple[int, float] | None = None  # (frame, wall time) of the touchdown
        self.start_wall = 0.0  # wall time of frame 0 (real time: the pacer's start)
        self.event: dict | None = None
        self.outbox: list[Outgoing] = []
        self._said: dict[str, float] = {}
        self._last_state_wall = -math.inf
        self._changed = False
        self.offboard = OffboardService(self)
        self.telemetry = TelemetryService(self)
        self.failure = FailureService(self)
        services = [self.offboard, self.telemetry, ActionService(self), ParamService(self), MissionService(self),
                    FtpService(self), TimesyncService(self), HeartbeatService(self), self.failure]
        services.append(CommandService(self, services))
        self._handlers: dict[str, Callable] = {}  # MAVLink message type -> its service's handler
        for service in services:
            for name, handler in service.messages.items():
                if name in self._handlers:
                    raise ValueError(f"message {name} handled twice")
                self._handlers[name] = handler

    # ------------------------------------------------------------------ state views
    @property
    def sim_time(self) -> float:
        return self.grid.time(self.k)

    @property
    def flying(self) -> bool:
        return self.phase == FLIGHT

    @property
    def over(self) -> bool:
        """The scenario has ended (touchdown or loss)."""
        return self.phase in (LANDED, LOST)

    def scenario_time(self) -> float:
        """``scen_t`` of the current frame (-1 before the scenario starts)."""
        if self.phase == FLIGHT:
            assert self.k0 is not None  # set when the flight starts
            return (self.k - self.k0) / self.cfg.rate
        if self.over:
            assert self.t_end is not None  # set at touchdown or loss
            return self.t_end
        return 0.0 if self.state.armed and self.state.mode == px4_modes.OFFBOARD else -1.0  # would start now

    @property
    def at_rest(self) -> bool:
        """The scenario is over and the vehicle will not change any more: lost, or landed and
        disarmed (or landed with the auto-disarm off)."""
        return self.phase == LOST or (self.phase == LANDED and not (self.state.armed and self._disarm_delay() > 0))

    def clock_ns(self, wall: float) -> int:
        """The vehicle's clock now (ns, TIMESYNC): sim time. In lockstep that is the time of the
        newest frame; in real time it runs on from the newest frame's emission at the speed-up, short
        of the next frame's time: a plant behind its pace (a loaded machine) keeps one clock with its
        stamps."""
        now = self.grid.ns(self.k)
        if self.cfg.lockstep:
            return now
        since = int(round(max(wall - self._last_state_wall, 0.0) * self.cfg.speedup * 1e9))
        return min(now + since, self.grid.ns(self.k + 1) - 1000)

    def system_status(self) -> int:
        if self.phase == LOST:
            return mavlink.MAV_STATE_EMERGENCY
        if self.state.failsafe:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.phase == FLIGHT or self.state.armed else mavlink.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        if self.phase == LANDED:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.phase == LOST:
            return mavlink.MAV_LANDED_STATE_UNDEFINED
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def reported_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state the vehicle reports for the current frame (its sensors' reading, through their faults)."""
        faulty = self.failure.reading
        if faulty is not None:
            return faulty[:3], faulty[3:]
        return self.raw_state()

    def reported_finite(self) -> bool:
        return self.failure.reading is None or bool(np.all(np.isfinite(self.failure.reading)))

    def raw_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The sensors' reading of the current frame, before any fault."""
        if self.sensors is None:
            return self.r, self.v
        return self.sensors.reading[:3], self.sensors.reading[3:]

    def heartbeat(self):
        return mk.heartbeat(self.identity, self.state.mode, self.state.armed, self.system_status())

    def for_me(self, target_system: int, target_component: int | None = None) -> bool:
        """Whether a message's target is this vehicle (0 = broadcast)."""
        return for_me(target_system, target_component, self.cfg.sysid)

    # ------------------------------------------------------------------ output
    def send(self, msg, link: str | None = None, addr: Address | None = None) -> None:
        if self.failure.link_down:  # a mavlink_signal fault: the offboard link carries nothing
            if link == "offboard":
                return
            link = link or "gcs"
        self.outbox.append(Outgoing(msg, link, addr))

    def reply(self, msg, origin: Origin) -> None:
        self.send(msg, origin.link, origin.addr)

    def say(self, severity: int, text: str, key: str | None = None, wall: float | None = None) -> None:
        """STATUSTEXT on every link; with ``key``, at most once per second per key."""
        if key is not None and wall is not None:
            if wall - self._said.get(key, -math.inf) < STATUSTEXT_PERIOD:
                return
            self._said[key] = wall
        log.info("STATUSTEXT %d: %s", severity, text)
        self.send(mk.statustext(severity, text))

    def drain(self) -> list[Outgoing]:
        out, self.outbox = self.outbox, []
        return out

    def state_changed(self) -> None:
        """Mode, arming, failsafe or phase changed: announce it (see :meth:`_flush_state_change`)."""
        self._changed = True

    def announce_state(self, wall: float) -> None:
        """Heartbeat and landed state now, then (lockstep) the waiting frame again."""
        self._changed = True
        self._flush_state_change(wall)

    def _flush_state_change(self, wall: float, resend: bool = True) -> None:
        """Heartbeat and landed state at once on a change. In lockstep, a change
        while waiting also re-sends the waiting frame, or, when the change starts the
        scenario, sends the next frame (one frozen step on, stamped t = 0);
        ``resend=False`` when a frame is being sent anyway."""
        if not self._changed:
            return
        self._changed = False
        self.send(self.heartbeat())
        self.send(mk.extended_sys_state(self.landed_state()))
        if resend and self.cfg.lockstep:
            if self.phase == PRE and self.state.armed and self.state.mode == px4_modes.OFFBOARD:
                # The scenario starts at the next latch. An answer to the frame sent before the
                # arming may be on its way; a new frame, one frozen step on, makes the first
                # flown step the answer to a frame that says t = 0, whatever the timing.
                self.law = None
                self.integrate(wall)
            else:
                self.resend_state(wall)

    # ------------------------------------------------------------------ frames
    def emit_frame(self, wall: float) -> None:
        """The sim-time streams due at the current frame, on each link."""
        now = self.sim_time
        for link, streams in self.streams.items():
            due = set(streams.due(st.SIM, now))
            for mid in SIM_ORDER:
                if mid in due:
                    for msg in self.telemetry.build(mid):
                        self.send(msg, link)
        self._last_state_wall = wall

    def resend_state(self, wall: float) -> None:
        """Re-send the offboard state of the current frame (lockstep, while waiting)."""
        for mid in STATE_ORDER:
            for msg in self.telemetry.build(mid):
                self.send(msg, "offboard")
        self._last_state_wall = wall

    def wall_tasks(self, wall: float) -> None:
        """Wall-clock duties: status streams, lockstep loss check and re-sends."""
        if self.cfg.lockstep:
            self.offboard.check_loss(wall)
            self._auto_disarm(wall)
            if self.failure.in_outage:
                self.failure.fly_outage(wall)
            if wall - self._last_state_wall >= self.cfg.resend_period:
                self.resend_state(wall)
        for link, streams in self.streams.items():
            for mid in streams.due(st.WALL, wall):
                for msg in self.telemetry.build(mid):
                    self.send(msg, link)
        self._flush_state_change(wall)

    # ------------------------------------------------------------------ stepping
    def start(self, wall: float) -> None:
        """Send frame 0 (and, in real time, latch the first step's thrust)."""
        self.start_wall = wall
        self.send(self.heartbeat())
        self.emit_frame(wall)
        if not self.cfg.lockstep:
            self.latch(wall)

    def tick(self, wall: float) -> None:
        """Real-time mode: fly the latched step, send the new frame, latch the next."""
        self.integrate(wall)
        self.latch(wall)

    def advance(self, wall: float) -> None:
        """Lockstep: latch the thrust at the waiting frame, fly one step, send the next."""
        self.latch(wall)
        self.integrate(wall)

    def latch(self, wall: float) -> None:
        """Decide the thrust held over ``[t_k, t_k + dt]`` (zero-order hold)."""
        self.offboard.check_loss(wall)
        if self.phase == PRE and self.state.armed and self.state.mode == px4_modes.OFFBOARD:
            self.phase, self.k0 = FLIGHT, self.k
            self.say(mavlink.MAV_SEVERITY_INFO, "Scenario started (t=0)")
            self.state_changed()
        self.law = self._thrust_law()
        if self.failure.busy:
            self.law = self.failure.latch(self.law)
        self.held_ms = self.state.setpoint_ms if self.law is not None and self.law.kind == VECTOR else None
        self.command_clipped = False
        if self.actuator is not None and self.law is not None:
            self._latch_actuator(self.actuator, self.law)
        self._flush_state_change(wall, resend=False)

    def _latch_actuator(self, actuator: Actuator, law: ThrustLaw) -> None:
        """Put the step's command on the engine's delay line; ``sp_ms`` names the newest that
        reaches the engine over the step. Hold and coast fly as commanded (the vehicle's own
        failsafe, not an offboard command) and restart the engine afterwards."""
        if law.kind != VECTOR:
            actuator.reset()
            return
        entry = actuator.latch(law.vector, self.state.setpoint_ms)
        self.command_clipped = entry.clipped
        self.held_ms = actuator.in_force()[-1][1].ms

    def _thrust_law(self) -> ThrustLaw | None:
        if self.phase != FLIGHT:
            return None  # dynamics frozen (before the scenario) or stopped (after)
        if self.state.armed and self.state.mode == px4_modes.OFFBOARD and self.state.setpoint is not None:
            return ThrustLaw(VECTOR, setpoint_ned_to_thrust_enu(self.state.setpoint))
        return ThrustLaw(HOLD if self.state.armed else COAST)

    def integrate(self, wall: float) -> None:
        law = self.law
        if law is not None:
            self._fly(law, wall)
        self.k += 1
        if self.sensors is not None:
            self.sensors.frame(self.r, self.v, started=self.phase != PRE)
        if self.failure.busy:
            self.failure.frame(wall)
        self._auto_disarm(wall)
        self.emit_frame(wall)
        self._flush_state_change(wall, resend=False)

    def _fly(self, law: ThrustLaw, wall: float) -> None:
        t0 = self.scenario_time()
        if self.actuator is not None and law.kind == VECTOR:
            pieces = self.actuator.pieces(t0)  # the engine: delay, lag, scale, misalignment
        else:
            pieces = [(t0, self.grid.dt, law)]
        r, v = self.r, self.v
        try:
            self.kernels.wait()
            for start, duration, piece_law in pieces:
                res = self.dyn.step(start, r, v, duration, piece_law)
                if res.touchdown:
                    break
                r, v = res.r, res.v
        except (FloatingPointError, StartError) as exc:
            self._lose(f"integration failed: {exc}", t0)
            return
        thrust, _ = self.dyn.thrust(piece_law, res.t, res.r, res.v)
        size = np.linalg.norm(thrust)
        if size > 0.0:
            self.thrust_dir = thrust / size
        self._note_saturation(res.clipped, wall)
        if res.touchdown:
            self._touchdown(res, wall)
        elif not in_model_range(res.r, res.v):
            self._lose(f"state out of model range (r={_brief(res.r)} m, v={_brief(res.v)} m/s)", res.t)
        else:
            self.r, self.v = res.r, res.v

    def _note_saturation(self, limit_clipped: bool, wall: float) -> None:
        """Count the step if the thrust limit or the profile's bounds acted; say so (the bounds once)."""
        if limit_clipped and not self.limit_clipping:
            self.say(mavlink.MAV_SEVERITY_WARNING, "Thrust limit reached: clipping", "clip", wall)
        if self.command_clipped and not self.bound_said:
            self.say(mavlink.MAV_SEVERITY_WARNING, "Thrust bound reached: command clipped")
            self.bound_said = True
        self.limit_clipping = limit_clipped
        self.clipping = limit_clipped or self.command_clipped
        self.saturated_steps += self.clipping

    def _disarm_delay(self) -> float:
        return self.params.value("COM_DISARM_LAND")

    def _auto_disarm(self, wall: float) -> None:
        """Disarm COM_DISARM_LAND after touchdown, as PX4 does once it detects its landing: on sim
        time; in lockstep on sim time or wall time, whichever is first (a client that steps the
        landed vehicle sees the disarm at once, one that stops stepping still sees it)."""
        if self.phase != LANDED or not self.state.armed or self.landed_at is None or self._disarm_delay() <= 0:
            return
        k, landed_wall = self.landed_at
        sim_waited, wall_waited = (self.k - k) / self.cfg.rate, wall - landed_wall
        waited = max(sim_waited, wall_waited) if self.cfg.lockstep else sim_waited
        if waited + 1e-9 >= self._disarm_delay():
            log.info("auto-disarm %.3g s after touchdown (%.3g s of sim time, %.3g s of wall time)",
                     waited, sim_waited, wall_waited)
            self.state.armed = False
            self.state_changed()

    def _touchdown(self, res, wall: float) -> None:
        r_f = [self.params.value(f"TD_RF_{a}") for a in "XYZ"]
        v_f = [self.params.value(f"TD_VF_{a}") for a in "XYZ"]
        eps_r, eps_v = touchdown_errors(res.r, res.v, r_f, v_f)
        v_z, v_h = float(res.v[2]), float(np.hypot(res.v[0], res.v[1]))
        r_h = float(np.hypot(res.r[0] - r_f[0], res.r[1] - r_f[1]))
        self.event = {"event": "touchdown", "t": res.t, "r_enu": mk.as_float_list(res.r),
                      "v_enu": mk.as_float_list(res.v), "eps_r": eps_r, "eps_v": eps_v,
                      "vertical_speed": abs(v_z), "horizontal_speed": v_h, "distance": r_h,
                      "saturated_steps": self.saturated_steps,
                      "thrust_energy": None if self.actuator is None or self.failure.engine_added
                      else self.actuator.energy, "faults": self.failure.flown}
        self.td_report = {"td_t": res.t, "td_eps_r": eps_r, "td_eps_v": eps_v, "td_vz": v_z, "td_vh": v_h,
                          "td_rh": r_h}
        self.phase, self.t_end, self.landed_at = LANDED, res.t, (self.k + 1, wall)
        self.r, self.v = res.r, np.zeros(3)  # the vehicle stops on the pad
        self.state.failsafe, self.thrust_dir = False, UP.copy()  # armed until the auto-disarm
        ms = self.grid.ms(self.k + 1)  # stamped like the frame that follows
        if not self.cfg.standard_only:
            for name, value in self.td_report.items():
                self.send(mk.named_float(ms, name, value))
        self.say(mavlink.MAV_SEVERITY_NOTICE, f"Touchdown t={res.t:.3f}s er={eps_r:.3g}m ev={eps_v:.3g}m/s")
        self.state_changed()
        self.on_touchdown(self.event)

    def _lose(self, reason: str, t: float) -> None:
        log.error("vehicle lost: %s", reason)
        self.phase, self.t_end, self.state.armed = LOST, t, False
        self.event = {"event": "lost", "t": t, "reason": reason}
        self.say(mavlink.MAV_SEVERITY_EMERGENCY, f"Vehicle lost: {reason}"[:50])
        self.state_changed()

    # ------------------------------------------------------------------ input
    def handle(self, msg, origin: Origin, wall: float) -> None:
        """Process one decoded message; never raises."""
        if origin.src == (self.cfg.sysid, COMPID):
            return  # our own packets looped back
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        try:
            handler(msg, origin, wall)
        except Exception as exc:  # a peer must not be able to crash the vehicle
            log.warning("error handling %s from %s: %s", msg.get_type(), origin.addr, exc)
        self._flush_state_change(wall)
