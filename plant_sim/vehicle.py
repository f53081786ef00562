"""The simulated autopilot: modes, arming, offboard rules, parameters, commands.

:class:`PlantVehicle` is the MAVLink state machine around :mod:`mavguide.truth.dynamics`.
It never touches a socket: decoded messages come in through :meth:`handle` with
their :class:`Origin`, and everything to send is queued as :class:`Outgoing` for
the event loop (:mod:`plant_sim.app`) to deliver. All timing decisions use the two
clocks it is given: the sim frame counter (``k``) and the wall time passed in.

Phases: ``pre`` (initial state held, sim time runs), ``flight`` (from the first
step flown armed in offboard: scenario t = 0), ``landed`` (touchdown) and ``lost``
(the state left the model's range or the integrator failed).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from mavguide.model.frames import setpoint_ned_to_thrust_enu
from plant_sim import messages as mk
from plant_sim import streams as st
from plant_sim.clock import StepGrid
from plant_sim.config import COMPID, SYSID, Address, PlantConfig
from mavguide.truth.dynamics import COAST, HOLD, VECTOR, Dynamics, ThrustLaw, touchdown_errors
from plant_sim.params import build_params
from plant_sim.setpoints import Rejection, SetpointMonitor, check_setpoint

log = logging.getLogger("plant_sim.vehicle")

PRE, FLIGHT, LANDED, LOST = "pre", "flight", "landed", "lost"
LINKS = ("gcs", "offboard")
OFFBOARD_MODE = mk.custom_mode(mk.MAIN_OFFBOARD)
HOLD_MODE = mk.custom_mode(mk.MAIN_AUTO, mk.SUB_AUTO_LOITER)
FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 magic, as PX4 / ArduPilot
MAX_ALTITUDE = 40_000.0  # m; the ISA troposphere formula breaks down above ~44 km
STATUSTEXT_PERIOD = 1.0  # s wall, per reason
UP = np.array([0.0, 0.0, 1.0])

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
TEMP_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED

SIM_ORDER = [  # order inside a frame: the offboard state (scen_t, LOCAL_POSITION_NED) last
    st.ATTITUDE, st.ATTITUDE_QUATERNION, st.GLOBAL_POSITION_INT, st.EXTENDED_SYS_STATE,
    st.NAMED_VALUE_FLOAT, st.LOCAL_POSITION_NED,
]


@dataclass(frozen=True)
class Origin:
    """Where a message came from: link name, UDP address, MAVLink (sysid, compid)."""

    link: str
    addr: Address
    src: tuple[int, int]


@dataclass(frozen=True)
class Outgoing:
    """A message to send: ``link`` None = every link, ``addr`` None = every peer."""

    msg: object
    link: str | None = None
    addr: Address | None = None


def _as_int(x: float) -> int | None:
    """A command parameter as an integer, or None if it is not one."""
    return int(x) if math.isfinite(x) and float(x).is_integer() else None


class PlantVehicle:
    """The vehicle's MAVLink behaviour and its true dynamics.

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
        self.params = build_params(config)
        self.dyn = Dynamics(config.vehicle, config.gusts, config.thrust_limit or None)
        # Load the compiled step now (a result thrown away): the first flown
        # step must not stall a lockstep client on a kernel load or compile.
        self.dyn.step(0.0, np.asarray(config.r0, float), np.asarray(config.v0, float), 1e-3, ThrustLaw(COAST))
        self.streams = {"gcs": st.StreamSet(st.GCS_DEFAULTS), "offboard": st.StreamSet(st.OFFBOARD_DEFAULTS)}
        self.on_touchdown = on_touchdown or (lambda event: None)
        self.link_stats = link_stats or (lambda: (0, 0))
        self.k = 0
        self.k0: int | None = None
        self.r = np.array(config.r0, dtype=float)
        self.v = np.array(config.v0, dtype=float)
        self.phase = PRE
        self.mode = HOLD_MODE
        self.armed = False
        self.failsafe = False
        self.setpoint: np.ndarray | None = None  # NED acceleration setpoint
        self.setpoint_ms: int | None = None  # the time_boot_ms that setpoint echoed
        self.held_ms: int | None = None  # ... of the setpoint held over the step just flown
        self.td_report: dict[str, float] = {}  # the touchdown report, repeated in every later frame
        self.monitor = SetpointMonitor()
        self.law: ThrustLaw | None = None
        self.thrust_dir = UP.copy()
        self.clipping = False
        self.t_end: float | None = None  # scenario time of touchdown (or loss)
        self.event: dict | None = None
        self.rejected = 0
        self.outbox: list[Outgoing] = []
        self._said: dict[str, float] = {}
        self._last_state_wall = -math.inf
        self._peers_seen: set = set()
        self._changed = False
        self._handlers = {
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_COUNT": self._on_mission_upload,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "TIMESYNC": self._on_timesync,
            "HEARTBEAT": self._on_heartbeat,
        }
        self._commands = {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mavlink2.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink2.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home,
        }

    # ------------------------------------------------------------------ state views
    @property
    def sim_time(self) -> float:
        return self.grid.time(self.k)

    def scenario_time(self) -> float:
        """``scen_t`` of the current frame (-1 before the scenario starts)."""
        if self.phase == FLIGHT:
            return (self.k - self.k0) / self.cfg.rate
        if self.phase in (LANDED, LOST):
            return self.t_end
        return 0.0 if self.armed and self.mode == OFFBOARD_MODE else -1.0  # would start now

    def system_status(self) -> int:
        if self.phase == LOST:
            return mavlink2.MAV_STATE_EMERGENCY
        if self.failsafe:
            return mavlink2.MAV_STATE_CRITICAL
        return mavlink2.MAV_STATE_ACTIVE if self.phase == FLIGHT else mavlink2.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        if self.phase == LANDED:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if self.phase == LOST:
            return mavlink2.MAV_LANDED_STATE_UNDEFINED
        return mavlink2.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------------ output helpers
    def _send(self, msg, link: str | None = None, addr: Address | None = None) -> None:
        self.outbox.append(Outgoing(msg, link, addr))

    def _reply(self, msg, origin: Origin) -> None:
        self._send(msg, origin.link, origin.addr)

    def say(self, severity: int, text: str, key: str | None = None, wall: float | None = None) -> None:
        """STATUSTEXT on every link; with ``key``, at most once per second per key."""
        if key is not None and wall is not None:
            if wall - self._said.get(key, -math.inf) < STATUSTEXT_PERIOD:
                return
            self._said[key] = wall
        log.info("STATUSTEXT %d: %s", severity, text)
        self._send(mk.statustext(severity, text))

    def drain(self) -> list[Outgoing]:
        out, self.outbox = self.outbox, []
        return out

    def _state_changed(self) -> None:
        self._changed = True

    def _flush_state_change(self, wall: float, resend: bool = True) -> None:
        """Heartbeat and landed state at once on a change. In lockstep, a change
        while waiting also re-sends the waiting frame (its scen_t may have turned
        from -1 to 0); ``resend=False`` when a frame is being sent anyway."""
        if not self._changed:
            return
        self._changed = False
        self._send(self._heartbeat())
        self._send(mk.extended_sys_state(self.landed_state()))
        if resend and self.cfg.lockstep:
            self.resend_state(wall)

    def _heartbeat(self):
        return mk.heartbeat(self.mode, self.armed, self.system_status())

    # ------------------------------------------------------------------ frames
    def _build(self, mid: int) -> list:
        """Current message(s) of one stream id."""
        ms = self.grid.ms(self.k)
        if mid == st.LOCAL_POSITION_NED:
            return [mk.local_position(ms, self.r, self.v)]
        if mid == st.NAMED_VALUE_FLOAT:
            out = [mk.named_float(ms, "scen_t", self.scenario_time())]
            if self.dyn.thrust_limit:
                out.append(mk.named_float(ms, "thr_clip", float(self.clipping)))
            if self.held_ms is not None and self.phase == FLIGHT:
                # Which setpoint flew the last step: the client measures its link's delay by it.
                out.append(mk.named_int(ms, "sp_ms", self.held_ms))
            out += [mk.named_float(ms, name, value) for name, value in self.td_report.items()]
            return out
        if mid == st.GLOBAL_POSITION_INT:
            return [mk.global_position(ms, self.r, self.v, self.cfg.home)]
        if mid == st.ATTITUDE:
            return [mk.attitude(ms, self.thrust_dir)]
        if mid == st.ATTITUDE_QUATERNION:
            return [mk.attitude_quaternion(ms, self.thrust_dir)]
        if mid == st.EXTENDED_SYS_STATE:
            return [mk.extended_sys_state(self.landed_state())]
        if mid == st.SYS_STATUS:
            malformed, unknown = self.link_stats()
            return [mk.sys_status(malformed, self.rejected, unknown)]
        if mid == st.HOME_POSITION:
            return [mk.home_position(self.cfg.home, self.grid.ns(self.k) // 1000)]
        if mid == st.HEARTBEAT:
            return [self._heartbeat()]
        return []

    def emit_frame(self, wall: float) -> None:
        """The sim-time streams due at the current frame, on each link."""
        now = self.sim_time
        for link in LINKS:
            due = set(self.streams[link].due(st.SIM, now))
            for mid in SIM_ORDER:
                if mid in due:
                    for msg in self._build(mid):
                        self._send(msg, link)
        self._last_state_wall = wall

    def resend_state(self, wall: float) -> None:
        """Re-send the offboard state of the current frame (lockstep, while waiting)."""
        for mid in (st.NAMED_VALUE_FLOAT, st.LOCAL_POSITION_NED):
            for msg in self._build(mid):
                self._send(msg, "offboard")
        self._last_state_wall = wall

    def wall_tasks(self, wall: float) -> None:
        """Wall-clock duties: status streams, lockstep loss check and re-sends."""
        if self.cfg.lockstep:
            self._check_loss(wall)
            if wall - self._last_state_wall >= self.cfg.resend_period:
                self.resend_state(wall)
        for link in LINKS:
            for mid in self.streams[link].due(st.WALL, wall):
                for msg in self._build(mid):
                    self._send(msg, link)
        self._flush_state_change(wall)

    # ------------------------------------------------------------------ stepping
    def start(self, wall: float) -> None:
        """Send frame 0 (and, in real time, latch the first step's thrust)."""
        self._send(self._heartbeat())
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
        self._check_loss(wall)
        if self.phase == PRE and self.armed and self.mode == OFFBOARD_MODE:
            self.phase, self.k0 = FLIGHT, self.k
            self.say(mavlink2.MAV_SEVERITY_INFO, "Scenario started (t=0)")
            self._state_changed()
        self.law = self._thrust_law()
        self.held_ms = self.setpoint_ms if self.law is not None and self.law.kind == VECTOR else None
        self._flush_state_change(wall, resend=False)

    def _thrust_law(self) -> ThrustLaw | None:
        if self.phase != FLIGHT:
            return None  # dynamics frozen (before the scenario) or stopped (after)
        if self.armed and self.mode == OFFBOARD_MODE and self.setpoint is not None:
            return ThrustLaw(VECTOR, setpoint_ned_to_thrust_enu(self.setpoint))
        return ThrustLaw(HOLD if self.armed else COAST)

    def integrate(self, wall: float) -> None:
        law = self.law
        if law is not None:
            self._fly(law, wall)
        self.k += 1
        self.emit_frame(wall)
        self._flush_state_change(wall, resend=False)

    def _fly(self, law: ThrustLaw, wall: float) -> None:
        t0 = self.scenario_time()
        try:
            res = self.dyn.step(t0, self.r, self.v, self.grid.dt, law)
        except FloatingPointError as exc:
            self._lose(f"integration failed: {exc}", t0)
            return
        thrust, _ = self.dyn.thrust(law, res.t, res.r, res.v)
        if np.linalg.norm(thrust) > 0.0:
            self.thrust_dir = thrust / np.linalg.norm(thrust)
        if res.clipped and not self.clipping:
            self.say(mavlink2.MAV_SEVERITY_WARNING, "Thrust limit reached: clipping", "clip", wall)
        self.clipping = res.clipped
        if res.touchdown:
            self._touchdown(res)
        elif not (np.all(np.isfinite(res.v)) and res.r[2] <= MAX_ALTITUDE):
            self._lose(f"state out of model range (z={res.r[2]:.0f} m)", res.t)
        else:
            self.r, self.v = res.r, res.v

    def _touchdown(self, res) -> None:
        r_f = [self.params.value(f"TD_RF_{a}") for a in "XYZ"]
        v_f = [self.params.value(f"TD_VF_{a}") for a in "XYZ"]
        eps_r, eps_v = touchdown_errors(res.r, res.v, r_f, v_f)
        v_z, v_h = float(res.v[2]), float(np.hypot(res.v[0], res.v[1]))
        r_h = float(np.hypot(res.r[0] - r_f[0], res.r[1] - r_f[1]))
        self.event = {"event": "touchdown", "t": res.t, "r_enu": mk.as_float_list(res.r),
                      "v_enu": mk.as_float_list(res.v), "eps_r": eps_r, "eps_v": eps_v,
                      "vertical_speed": abs(v_z), "horizontal_speed": v_h, "distance": r_h}
        self.td_report = {"td_t": res.t, "td_eps_r": eps_r, "td_eps_v": eps_v, "td_vz": v_z, "td_vh": v_h,
                          "td_rh": r_h}
        self.phase, self.t_end = LANDED, res.t
        self.r, self.v = res.r, np.zeros(3)  # the vehicle stops on the pad
        self.armed, self.failsafe, self.thrust_dir = False, False, UP.copy()
        ms = self.grid.ms(self.k + 1)  # stamped like the frame that follows
        for name, value in self.td_report.items():
            self._send(mk.named_float(ms, name, value))
        self.say(mavlink2.MAV_SEVERITY_NOTICE, f"Touchdown t={res.t:.3f}s er={eps_r:.3g}m ev={eps_v:.3g}m/s")
        self._state_changed()
        self.on_touchdown(self.event)

    def _lose(self, reason: str, t: float) -> None:
        log.error("vehicle lost: %s", reason)
        self.phase, self.t_end, self.armed = LOST, t, False
        self.event = {"event": "lost", "t": t, "reason": reason}
        self.say(mavlink2.MAV_SEVERITY_EMERGENCY, f"Vehicle lost: {reason}"[:50])
        self._state_changed()

    def _check_loss(self, wall: float) -> None:
        """Setpoint-loss failsafe (sim time in real-time mode, wall time in lockstep)."""
        if self.mode != OFFBOARD_MODE:
            return
        timeout = self.params.value("COM_OF_LOSS_T")
        if self.monitor.age(self.sim_time, wall, self.cfg.lockstep) <= timeout:
            return
        self.mode = HOLD_MODE
        if self.armed and self.phase == FLIGHT:
            self.failsafe = True
            self.say(mavlink2.MAV_SEVERITY_CRITICAL, f"Failsafe: no setpoint for {timeout:g}s, hold vel")
        else:
            self.say(mavlink2.MAV_SEVERITY_WARNING, "Offboard: setpoints stopped, mode HOLD")
        self._state_changed()

    # ------------------------------------------------------------------ input
    def handle(self, msg, origin: Origin, wall: float) -> None:
        """Process one decoded message; never raises."""
        if origin.src == (SYSID, COMPID):
            return  # our own packets looped back
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        try:
            handler(msg, origin, wall)
        except Exception as exc:  # a peer must not be able to crash the vehicle
            log.warning("error handling %s from %s: %s", msg.get_type(), origin.addr, exc)
        self._flush_state_change(wall)

    @staticmethod
    def _for_me(target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, SYSID):
            return False
        return target_component is None or target_component in (0, COMPID)

    def _on_heartbeat(self, msg, origin: Origin, wall: float) -> None:
        key = (origin.link, origin.addr, origin.src)
        if key not in self._peers_seen:
            self._peers_seen.add(key)
            log.info("%s link: peer %d/%d at %s:%d (type %d)", origin.link, *origin.src, *origin.addr, msg.type)
            # Greet a new peer at once instead of at the next 1 Hz heartbeat, so a
            # client that waits for a heartbeat to connect does not wait a second.
            self._reply(self._heartbeat(), origin)

    def _on_setpoint(self, msg, origin: Origin, wall: float) -> None:
        checked = check_setpoint(msg, SYSID, COMPID)
        if isinstance(checked, Rejection):
            self.rejected += 1
            self.say(mavlink2.MAV_SEVERITY_WARNING, checked.text, "sp-" + checked.key, wall)
            return
        self.setpoint, self.setpoint_ms = checked, msg.time_boot_ms
        self.monitor.record(self.sim_time, wall)
        if self.cfg.lockstep and msg.time_boot_ms == self.grid.ms(self.k):
            self.advance(wall)

    # ------------------------------------------------------------------ modes and arming
    def _request_mode(self, main: int, sub: int, wall: float) -> tuple[int, str | None]:
        """Switch mode; returns the MAV_RESULT and, if refused, why."""
        if main == mk.MAIN_OFFBOARD:
            if not self.monitor.streaming(self.sim_time, wall, self.cfg.lockstep,
                                          self.params.value("COM_OF_LOSS_T")):
                return TEMP_REJECTED, "Offboard rejected: no setpoint stream >2 Hz"
            new = OFFBOARD_MODE
        elif (main, sub) == (mk.MAIN_AUTO, mk.SUB_AUTO_LOITER):
            new = HOLD_MODE
        else:
            return DENIED, f"Mode {main}/{sub} unsupported (offboard 6, hold 4/3)"
        if new != self.mode:
            self.mode = new
            self._state_changed()
        if new == OFFBOARD_MODE and self.failsafe:
            self.failsafe = False
            self._state_changed()
        return ACCEPTED, None

    def _on_set_mode(self, msg, origin: Origin, wall: float) -> None:
        if not self._for_me(msg.target_system):
            return
        if not msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.say(mavlink2.MAV_SEVERITY_WARNING, "SET_MODE needs the custom mode flag", "setmode", wall)
            return
        result, why = self._request_mode(*mk.decode_custom_mode(msg.custom_mode), wall)
        if why:
            self.say(mavlink2.MAV_SEVERITY_WARNING, why, "mode", wall)

    def _cmd_set_mode(self, p, origin: Origin, wall: float):
        base, main, sub = _as_int(p[0]), _as_int(p[1]), _as_int(p[2])
        if base is None or main is None or sub is None:
            return DENIED, []
        if not base & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.say(mavlink2.MAV_SEVERITY_WARNING, "DO_SET_MODE needs param1 custom flag (1)", "mode", wall)
            return DENIED, []
        result, why = self._request_mode(main, sub, wall)
        if why:
            self.say(mavlink2.MAV_SEVERITY_WARNING, why, "mode", wall)
        return result, []

    def _cmd_arm(self, p, origin: Origin, wall: float):
        want = _as_int(p[0])
        if want not in (0, 1):
            return DENIED, []
        if want == 1:
            if self.phase in (LANDED, LOST):
                self.say(mavlink2.MAV_SEVERITY_WARNING, "Arming denied: scenario is over", "arm", wall)
                return DENIED, []
            if not self.armed:
                self.armed = True
                self.say(mavlink2.MAV_SEVERITY_INFO, "Armed")
                self._state_changed()
            return ACCEPTED, []
        if self.armed and self.phase == FLIGHT and _as_int(p[1]) != FORCE_DISARM:
            self.say(mavlink2.MAV_SEVERITY_WARNING, "Disarm denied: in flight (force 21196)", "arm", wall)
            return DENIED, []
        if self.armed:
            self.armed = False
            self.say(mavlink2.MAV_SEVERITY_INFO, "Disarmed")
            self._state_changed()
        return ACCEPTED, []

    # ------------------------------------------------------------------ commands
    def _on_command_long(self, msg, origin: Origin, wall: float) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(msg, params, origin, wall)

    def _on_command_int(self, msg, origin: Origin, wall: float) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._command(msg, params, origin, wall)

    def _command(self, msg, params, origin: Origin, wall: float) -> None:
        """Exactly one COMMAND_ACK per command addressed to us; replies follow it."""
        if not self._for_me(msg.target_system, msg.target_component):
            return  # for another system or component: not ours to answer
        handler = self._commands.get(msg.command)
        result, extra = UNSUPPORTED, []
        if handler is not None:
            try:
                result, extra = handler([float(x) for x in params], origin, wall)
            except Exception as exc:
                log.warning("command %d failed: %s", msg.command, exc)
                result, extra = mavlink2.MAV_RESULT_FAILED, []
        log.info("%s link: command %d from %d/%d -> result %d", origin.link, msg.command, *origin.src, result)
        self._reply(mk.command_ack(msg.command, result, origin.src), origin)
        for m in extra:
            self._reply(m, origin)

    def _cmd_set_interval(self, p, origin: Origin, wall: float):
        mid = _as_int(p[0])
        if mid is None or not math.isfinite(p[1]):
            return DENIED, []
        ok = self.streams[origin.link].set_interval(mid, p[1])
        return (ACCEPTED if ok else DENIED), []

    def _cmd_get_interval(self, p, origin: Origin, wall: float):
        mid = _as_int(p[0])
        interval = self.streams[origin.link].interval_us(mid) if mid is not None else None
        if interval is None:
            return DENIED, []
        if interval == 0:  # every frame
            interval = int(round(self.grid.dt * 1e6))
        return ACCEPTED, [mk.message_interval(mid, interval)]

    def _cmd_request_message(self, p, origin: Origin, wall: float):
        mid = _as_int(p[0])
        if mid == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return ACCEPTED, [mk.autopilot_version()]
        built = self._build(mid) if mid is not None else []
        return (ACCEPTED, built) if built else (DENIED, [])

    def _cmd_request_capabilities(self, p, origin: Origin, wall: float):
        return ACCEPTED, [mk.autopilot_version()]

    def _cmd_get_home(self, p, origin: Origin, wall: float):
        return ACCEPTED, self._build(st.HOME_POSITION)

    # ------------------------------------------------------------------ parameters
    def _param_msg(self, index: int):
        param = self.params.by_index(index)
        return mk.param_value(param.name, param.value, len(self.params), index)

    def _on_param_request_list(self, msg, origin: Origin, wall: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            for i in range(len(self.params)):
                self._reply(self._param_msg(i), origin)

    def _on_param_request_read(self, msg, origin: Origin, wall: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        if msg.param_index >= 0:
            index = msg.param_index if self.params.by_index(msg.param_index) else None
        else:
            index = self.params.index(msg.param_id) if self.params.get(msg.param_id) else None
        if index is None:
            self.say(mavlink2.MAV_SEVERITY_WARNING, f"Unknown parameter {msg.param_id!s:.16}", "param", wall)
            return
        self._reply(self._param_msg(index), origin)

    def _on_param_set(self, msg, origin: Origin, wall: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        name = str(msg.param_id)
        why = self.params.try_set(name, float(msg.param_value))
        if why is not None:
            self.say(mavlink2.MAV_SEVERITY_WARNING, f"Param set refused: {why}"[:50], "param", wall)
            if self.params.get(name):
                self._reply(self._param_msg(self.params.index(name)), origin)
            return
        if name == "THR_LIMIT":
            self.dyn = dataclasses.replace(self.dyn, thrust_limit=self.params.value(name) or None)
        log.info("param %s = %g", name, self.params.value(name))
        self._send(self._param_msg(self.params.index(name)))  # a change is broadcast

    # ------------------------------------------------------------------ missions, FTP, time
    def _on_mission_request_list(self, msg, origin: Origin, wall: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            self._reply(mk.mission_count(origin.src, msg.mission_type), origin)

    def _on_mission_clear_all(self, msg, origin: Origin, wall: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            self._reply(mk.mission_ack(origin.src, mavlink2.MAV_MISSION_ACCEPTED, msg.mission_type), origin)

    def _on_mission_upload(self, msg, origin: Origin, wall: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            self._reply(mk.mission_ack(origin.src, mavlink2.MAV_MISSION_UNSUPPORTED, msg.mission_type), origin)

    def _on_ftp(self, msg, origin: Origin, wall: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            self._reply(mk.ftp_reply(msg.payload, origin.src), origin)

    def _on_timesync(self, msg, origin: Origin, wall: float) -> None:
        if msg.tc1 == 0:  # a request; tc1 != 0 would be a reply to a request we never sent
            self._reply(mk.timesync(max(self.grid.ns(self.k), 1), msg.ts1), origin)
