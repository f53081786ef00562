"""``mavguide node``: closed-loop Algorithm 1 guidance over MAVLink (offboard).

The node follows PX4's offboard conventions, so it flies plant_sim and any
vehicle that behaves like PX4:

1. listen on the offboard link, wait for a vehicle heartbeat and a valid
   LOCAL_POSITION_NED; target that system and component explicitly;
2. stream SET_POSITION_TARGET_LOCAL_NED acceleration setpoints (type_mask 3135)
   for at least a second, request the offboard mode (MAV_CMD_DO_SET_MODE,
   custom main mode 6) and arm, checking every COMMAND_ACK and the heartbeat;
3. fly: on every new state, replan when due (:mod:`mavguide.guidance.closed_loop`) and
   send the command for the next step, converted to NED with standard gravity
   compensated; every setpoint echoes the state's ``time_boot_ms`` (lockstep);
4. at touchdown (landed state ON_GROUND, or disarmed in flight) print a summary.

Scenario time: plant_sim sends a NAMED_VALUE_FLOAT ``scen_t`` with each state;
a vehicle without it gets t = 0 at the first state seen armed in offboard.
Touchdown errors: the vehicle's own ``td_eps_r`` / ``td_eps_v`` (plant_sim) when
reported, else the node's estimate from the last state flown.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavguide.guidance.algorithm1 import warm_up
from mavguide.guidance.closed_loop import ClosedLoopGuidance, GuidanceSettings
from mavguide.cli.common import ArgumentParser, fail, finite_float
from mavguide.model.frames import control_to_setpoint_ned, ned_to_enu
from mavguide.model.gusts import GustProfile
from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import connect
from mavguide.mavlink.vocabulary import (
    FRAME_LOCAL_NED, MAV_AUTOPILOT_INVALID, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE,
    MAV_LANDED_STATE_ON_GROUND, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS, MAV_RESULT_TEMPORARILY_REJECTED, MAV_STATE_CRITICAL,
    MAV_STATE_EMERGENCY, MAV_TYPE_ONBOARD_CONTROLLER, PX4_MAIN_MODE_OFFBOARD, TYPE_MASK_ACCEL,
    is_autopilot_heartbeat,
)
from mavguide.model.physics import Environment

PROG = "mavguide node"
EXIT_LANDED = 0
EXIT_NOT_LANDED = 1
EXIT_REFUSED = 3
EXIT_SILENT = 4
EXIT_FAILSAFE = 5
EXIT_NO_PLAN = 6


class NodeError(Exception):
    """A failure the node reports in one line and exits on."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class NodeConfig:
    """Settings of the node (see ``mavguide node --help``)."""

    connect: str = "udpin:0.0.0.0:14540"
    rate: float = 50.0
    guidance: GuidanceSettings = GuidanceSettings()
    oracle_wind: GustProfile | None = None
    stream_before_offboard: float = 1.0  # s of vehicle time
    connect_timeout: float = 30.0  # s wall
    ack_timeout: float = 3.0  # s wall per command attempt
    command_attempts: int = 3
    silence_timeout: float = 5.0  # s wall without any message from the vehicle
    source_system: int = 245
    source_component: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    max_flight_time: float = 600.0  # s of scenario time


@dataclass
class _VehicleView:
    """What the node knows of the vehicle, from its messages."""

    time_boot_ms: int | None = None
    r_enu: np.ndarray | None = None
    v_enu: np.ndarray | None = None
    scen_t: dict = field(default_factory=dict)  # time_boot_ms -> scenario time (last few frames)
    clock: tuple | None = None  # (time_boot_ms, scenario time) of the last frame that carried scen_t
    armed: bool = False
    custom_mode: int = 0
    system_status: int = 0
    landed_state: int = 0
    touchdown: dict = field(default_factory=dict)  # td_t, td_eps_r, td_eps_v
    last_heard: float = 0.0  # wall

    @property
    def offboard(self) -> bool:
        return px4_modes.is_offboard(self.custom_mode)


class GuidanceNode:
    """The guidance process: one MAVLink connection, one closed-loop guidance law.

    Parameters
    ----------
    config : NodeConfig
    publisher : object, optional
        Telemetry sink with ``state/setpoint/plan/event(dict)`` and
        ``mavlink(name, bytes)`` methods (e.g. the Zenoh TelemetryPublisher).
    log : callable
        Progress lines (stderr by default).
    """

    def __init__(self, config: NodeConfig, publisher=None, log=None):
        self.cfg = config
        env = Environment(gusts=config.oracle_wind) if config.oracle_wind is not None else Environment()
        self.guidance = ClosedLoopGuidance(config.guidance, env)
        self.publisher = publisher
        started = time.monotonic()
        self.log = log or (lambda text: print(f"[node {time.monotonic() - started:6.2f} s] {text}",
                                              file=sys.stderr, flush=True))
        self.vehicle = _VehicleView()
        self.monitor = _link_monitor() if publisher is not None else None
        self.conn = None
        self.setpoints_sent = 0
        self.events: list[dict] = []
        self._last_flight_state = None  # (t, r, v) of the last state flown
        self._t_zero_ms = None  # time_boot_ms of scenario t = 0 (vehicles without scen_t)
        self._flying = False
        self._answered_ms = None
        self._answered_wall = None  # wall time a new state was last answered
        self._last_setpoint = None
        self._last_sent_wall = 0.0
        self._last_heartbeat = 0.0
        self._previous_state_t = None  # scenario time of the previous state answered

    # ------------------------------------------------------------------ I/O
    def open(self) -> None:
        try:
            self.conn = connect(self.cfg.connect, self.cfg.source_system, self.cfg.source_component,
                                autoreconnect=True)
        except Exception as exc:  # pymavlink raises bare exceptions for bad devices
            raise NodeError(f"cannot open {self.cfg.connect}: {exc}", 2) from None

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def _send(self, msg) -> None:
        self.conn.mav.send(msg)
        if self.publisher is not None:
            self.publisher.mavlink(msg.get_type(), bytes(msg.get_msgbuf()))

    def _receive(self, timeout: float):
        """One message from the vehicle (or None after ``timeout``); keeps the view current."""
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is None:
            return None
        if msg.get_type() == "BAD_DATA":
            return None
        if self.conn.target_system and msg.get_srcSystem() != self.conn.target_system:
            return None  # another system on the link (a GCS, another vehicle)
        if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() != self.conn.target_component:
            return None  # a camera or gimbal of the same system: its heartbeat is not the autopilot's
        self.vehicle.last_heard = time.monotonic()
        self._absorb(msg)
        self._publish_received(msg)
        return msg

    def _publish_received(self, msg) -> None:
        """The raw frame, and the state and link events it makes (the bridge's schema)."""
        if self.publisher is None:
            return
        self.publisher.mavlink(msg.get_type(), bytes(msg.get_msgbuf()))
        for topic, fields in self.monitor.update(msg, time.time()):
            self.publisher.publish_json(topic, fields)

    def _absorb(self, msg) -> None:
        kind, view = msg.get_type(), self.vehicle
        if kind == "HEARTBEAT":
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            if msg.system_status in (MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY) and view.system_status != msg.system_status:
                self._event("failsafe", system_status=msg.system_status)
            view.armed, view.custom_mode, view.system_status = armed, msg.custom_mode, msg.system_status
        elif kind == "LOCAL_POSITION_NED":
            ned = np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz])
            if all(np.all(np.isfinite(x)) for x in ned):
                view.time_boot_ms = msg.time_boot_ms
                view.r_enu, view.v_enu = ned_to_enu(ned[0]), ned_to_enu(ned[1])
        elif kind == "NAMED_VALUE_FLOAT":
            name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name
            if name == "scen_t":
                view.scen_t[msg.time_boot_ms] = float(msg.value)
                if msg.value >= 0.0:
                    view.clock = (msg.time_boot_ms, float(msg.value))
                if len(view.scen_t) > 64:
                    view.scen_t.pop(next(iter(view.scen_t)))
            elif name in ("td_t", "td_eps_r", "td_eps_v"):
                view.touchdown[name] = float(msg.value)
        elif kind == "EXTENDED_SYS_STATE":
            view.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            self.log(f"vehicle: {msg.text}")

    def _event(self, name: str, **data) -> None:
        t = None if self.vehicle.time_boot_ms is None else self.vehicle.time_boot_ms / 1000.0
        event = {"event": name, "t": t, "scenario_t": self._scenario_time(latch=False), "wall": time.time(), **data}
        self.events.append(event)
        if self.publisher is not None:
            self.publisher.event(event)

    # ------------------------------------------------------------------ phases
    def run(self) -> dict:
        """Connect, enter offboard, fly to touchdown. Returns the summary dictionary."""
        warm_up()  # the first plan must not cost a kernel load inside the loop
        self.open()
        try:
            self._wait_for_vehicle()
            self._wait_for_state()
            self._first_plan()
            self._stream_for(self.cfg.stream_before_offboard)
            self._command_until_accepted(MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                         PX4_MAIN_MODE_OFFBOARD, 0, 0, 0, 0, 0], "offboard mode")
            self._command_until_accepted(MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], "arm")
            self._event("offboard")
            start = time.monotonic()
            landed = self._fly()
            return {**self._summary(landed), "wall_flight_s": time.monotonic() - start}
        finally:
            self.close()

    def _heartbeat(self, force: bool = False) -> None:
        """Our own HEARTBEAT (an onboard controller) at 1 Hz, as a companion computer sends."""
        now = time.monotonic()
        if force or now - self._last_heartbeat >= 1.0:
            self._last_heartbeat = now
            self._send(self.conn.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def _wait_for_vehicle(self) -> None:
        deadline = time.monotonic() + self.cfg.connect_timeout
        greeted = False
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if not greeted:
                # udpin learns the peer from its first packet: say hello at once, so
                # a vehicle that greets new peers answers without waiting its 1 Hz.
                self._heartbeat(force=True)
                greeted = True
            if is_autopilot_heartbeat(msg) and msg.get_srcSystem() != self.cfg.source_system:
                self.conn.target_system = msg.get_srcSystem()
                self.conn.target_component = msg.get_srcComponent()
                self.vehicle.last_heard = time.monotonic()
                self._absorb(msg)
                self._publish_received(msg)
                self.log(f"vehicle {self.conn.target_system}/{self.conn.target_component} on {self.cfg.connect}")
                return
        raise NodeError(f"no vehicle heartbeat on {self.cfg.connect} within {self.cfg.connect_timeout:g} s", EXIT_SILENT)

    def _wait_for_state(self) -> None:
        deadline = time.monotonic() + self.cfg.connect_timeout
        while self.vehicle.r_enu is None:
            if time.monotonic() > deadline:
                raise NodeError(f"no LOCAL_POSITION_NED from the vehicle within {self.cfg.connect_timeout:g} s", EXIT_SILENT)
            self._receive(0.2)
            self._heartbeat()
        if self.vehicle.r_enu[2] <= 0.0:
            raise NodeError(f"the vehicle is not above the pad (altitude {self.vehicle.r_enu[2]:.3f} m)", EXIT_REFUSED)

    def _first_plan(self) -> None:
        """The plan flown from t = 0, from the held initial state; no plan, no flight."""
        view = self.vehicle
        first = self.guidance.update(0.0, view.r_enu, view.v_enu)
        self._publish_plan(first, 0.0)
        if self.guidance.plan is None:
            raise NodeError(f"cannot plan a landing from the vehicle's state: {first.message}", EXIT_NO_PLAN)

    def _stream_for(self, seconds: float) -> None:
        """Answer states with setpoints until ``seconds`` of vehicle time passed."""
        start_ms = self.vehicle.time_boot_ms
        while self.vehicle.time_boot_ms - start_ms < seconds * 1000.0:
            self._step(0.05)

    def _command_until_accepted(self, command: int, params: list, what: str) -> None:
        """COMMAND_LONG with retries; keeps streaming setpoints while waiting."""
        for attempt in range(self.cfg.command_attempts):
            self._send(self.conn.mav.command_long_encode(
                self.conn.target_system, self.conn.target_component, command, attempt, *params))
            deadline = time.monotonic() + self.cfg.ack_timeout
            while time.monotonic() < deadline:
                msg = self._step(0.05)
                if msg is None or msg.get_type() != "COMMAND_ACK" or msg.command != command:
                    continue
                if msg.result == MAV_RESULT_ACCEPTED:
                    self.log(f"{what}: accepted")
                    return
                if msg.result == MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + self.cfg.ack_timeout  # the final ACK follows
                elif msg.result == MAV_RESULT_TEMPORARILY_REJECTED:
                    self.log(f"{what}: temporarily rejected, retrying")
                    break
                else:
                    raise NodeError(f"the vehicle refused {what} (MAV_RESULT {msg.result})", EXIT_REFUSED)
        raise NodeError(f"no COMMAND_ACK for {what} after {self.cfg.command_attempts} attempts", EXIT_SILENT)

    def _fly(self) -> bool:
        """Answer every state until touchdown; True if the vehicle landed.

        The flight ends without a landing (NodeError, EXIT_FAILSAFE) when the
        vehicle disarms or leaves the offboard mode before touching down, or
        reports a failsafe (CRITICAL or EMERGENCY).
        """
        while True:
            self._step(0.05)
            view = self.vehicle
            if self._landed():
                self._collect_touchdown_report()
                return True
            problem = None
            if not view.armed:
                problem = "the vehicle disarmed in flight"
            elif not view.offboard:
                problem = f"the vehicle left the offboard mode (custom_mode {view.custom_mode})"
            elif view.system_status in (MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY):
                problem = f"the vehicle reports a failsafe (system_status {view.system_status})"
            if problem is not None:
                self._collect_touchdown_report(0.2)  # a touchdown may be on its way
                if self._landed():
                    return True
                raise NodeError(f"{problem} at t={self._scenario_time(latch=False)} s; not landed", EXIT_FAILSAFE)
            t = self._scenario_time(latch=False)
            if t is not None and t > self.cfg.max_flight_time:
                return False

    def _landed(self) -> bool:
        """On the ground: the landed state says so, or the vehicle reported its touchdown
        (plant_sim sends td_* before the frame that shows it stopped on the pad)."""
        return self.vehicle.landed_state == MAV_LANDED_STATE_ON_GROUND or "td_t" in self.vehicle.touchdown

    def _collect_touchdown_report(self, wait: float = 0.3) -> None:
        """The vehicle's own touchdown errors may follow the landed state by a frame."""
        deadline = time.monotonic() + wait
        while "td_eps_v" not in self.vehicle.touchdown and time.monotonic() < deadline:
            self._receive(0.05)

    # ------------------------------------------------------------------ the loop
    def _step(self, timeout: float):
        """Receive one message; on a new state, replan if due and send a setpoint."""
        msg = self._receive(min(timeout, 1.0 / self.cfg.rate))
        self._heartbeat()
        if self._last_setpoint is not None and time.monotonic() - self._last_sent_wall > 1.0 / self.cfg.rate:
            # Keep the offboard stream alive at `rate` between states (PX4 needs > 2 Hz).
            self._send(self._last_setpoint)
            self._last_sent_wall = time.monotonic()
        now = time.monotonic()
        if now - self.vehicle.last_heard > self.cfg.silence_timeout:
            raise NodeError(f"vehicle silent for {self.cfg.silence_timeout:g} s", EXIT_SILENT)
        if self._answered_wall is not None and now - self._answered_wall > self.cfg.silence_timeout:
            # Heartbeats may go on (wall clock) while no new state comes: a stalled vehicle.
            raise NodeError(f"no new state from the vehicle for {self.cfg.silence_timeout:g} s "
                            f"(its clock stopped at time_boot_ms {self._answered_ms})", EXIT_SILENT)
        if msg is None:
            return None
        if msg.get_type() == "LOCAL_POSITION_NED":
            if self.vehicle.time_boot_ms != self._answered_ms:
                self._answer_state()
                self._answered_wall = now
            elif self._last_setpoint is not None:
                self._send(self._last_setpoint)  # a re-sent frame: our answer may have been lost
        return msg

    def _scenario_time(self, latch: bool = True) -> float | None:
        """Scenario time of the current state, None before the scenario.

        plant_sim stamps each frame with ``scen_t``; a frame that lost it gets the
        last stamp advanced by the ``time_boot_ms`` difference. A vehicle that
        never sends it gets t = 0 at its first state armed in offboard (latched
        then; ``latch=False`` only reads).
        """
        view = self.vehicle
        if view.time_boot_ms in view.scen_t:
            t = view.scen_t[view.time_boot_ms]
            return t if t >= 0.0 else None
        if view.clock is not None:
            ms, t = view.clock
            return t + (view.time_boot_ms - ms) / 1000.0
        if view.armed and view.offboard:
            if self._t_zero_ms is None:
                if not latch:
                    return None
                self._t_zero_ms = view.time_boot_ms
            return (view.time_boot_ms - self._t_zero_ms) / 1000.0
        return None

    def _answer_state(self) -> None:
        view = self.vehicle
        self._answered_ms = view.time_boot_ms
        t = self._scenario_time()
        # Flying on our commands: the scenario runs and the vehicle is armed in
        # offboard. Otherwise the observer must not take ignored commands for a
        # disturbance, and the pre-flight setpoint is the plan's first command.
        flying = t is not None and view.armed and view.offboard and not self._landed()
        if flying:
            if not self._flying:
                self.guidance.force_replan()  # the first flown state: plan from it, not from the held one
                self._flying = True
            self.guidance.observe(t, view.r_enu, view.v_enu)
            new = self.guidance.update(t, view.r_enu, view.v_enu)
            if new is not None:
                self._publish_plan(new, t)
        t_plan = t if flying else 0.0
        dt = self._step_length(t if flying else None)
        a_c = self.guidance.command(t_plan, dt)
        if flying:
            self.guidance.issue(a_c)
            self._last_flight_state = (t, view.r_enu.copy(), view.v_enu.copy())
        self._send_setpoint(a_c, view.time_boot_ms, t if flying else None)

    def _step_length(self, t: float | None) -> float:
        """How long this command will be held: the vehicle's state interval as
        measured (its step in lockstep), else the setpoint period."""
        dt = 1.0 / self.cfg.rate
        if t is not None and self._previous_state_t is not None:
            measured = t - self._previous_state_t
            if 1e-4 <= measured <= 0.5:
                dt = measured
        self._previous_state_t = t
        return dt

    def _send_setpoint(self, a_c, time_boot_ms: int, t: float | None) -> None:
        a_sp = control_to_setpoint_ned(a_c)
        self._last_setpoint = self.conn.mav.set_position_target_local_ned_encode(
            time_boot_ms, self.conn.target_system, self.conn.target_component,
            FRAME_LOCAL_NED, TYPE_MASK_ACCEL, 0, 0, 0, 0, 0, 0, *a_sp.tolist(), 0, 0)
        self._send(self._last_setpoint)
        self._last_sent_wall = time.monotonic()
        self.setpoints_sent += 1
        if self.publisher is not None:
            self.publisher.setpoint({"t": time_boot_ms / 1000.0, "a_ned": a_sp.tolist(), "type_mask": TYPE_MASK_ACCEL,
                                     "coordinate_frame": FRAME_LOCAL_NED, "scenario_t": t,
                                     "a_c_enu": np.asarray(a_c).tolist()})

    def _publish_plan(self, plan, t: float) -> None:
        if not plan.success:
            fallback = "flying the last good plan" if self.guidance.plan is not None else "no plan to fly"
            self.log(f"plan failed at t={t:.2f} s: {plan.message} ({fallback})")
        if self.publisher is None:
            return
        fields = {"t": self.vehicle.time_boot_ms / 1000.0, "scenario_t": t, "success": plan.success,
                  "message": plan.message, "iterations": plan.iterations, "compute_s": plan.compute_s}
        if plan.success:
            # How far the last iteration moved the end point: what further iterations
            # could still change (the plan's own model lands exactly).
            size = np.linalg.norm(plan.a0) + np.linalg.norm(plan.a1) * plan.T
            predicted = float(plan.change_history[-1] * size * plan.T**2 / 2) if plan.iterations > 1 else None
            fields.update({"T": plan.T, "time_to_go": plan.T, "T_final": t + plan.T, "a0": plan.a0.tolist(),
                           "a1": plan.a1.tolist(), "cost": plan.cost, "eps": {"eps_r": predicted}})
        self.publisher.plan(fields)

    # ------------------------------------------------------------------ summary
    def _summary(self, landed: bool) -> dict:
        rf, vf = self.guidance.rf, self.guidance.vf
        report = self.vehicle.touchdown
        if "td_t" in report:  # the last, partial step
            self.guidance.finish(report["td_t"])
        if "td_eps_r" in report and "td_eps_v" in report:
            eps_r, eps_v, source = report["td_eps_r"], report["td_eps_v"], "vehicle"
            t_td = report.get("td_t")
        elif self._last_flight_state is not None:
            t_td, r, v = self._last_flight_state
            eps_r, eps_v, source = float(np.linalg.norm(r - rf)), float(np.linalg.norm(v - vf)), "node"
        else:
            t_td = eps_r = eps_v = None
            source = "none"
        summary = {
            "event": "summary", "landed": landed, "t_touchdown": t_td, "eps_r": eps_r, "eps_v": eps_v,
            "eps_source": source, **self.guidance.stats.summary(), "setpoints_sent": self.setpoints_sent,
            "failsafe": any(e["event"] == "failsafe" for e in self.events),
        }
        if self.guidance.stats.last_failure:
            summary["last_plan_failure"] = self.guidance.stats.last_failure
        if self.publisher is not None:
            self.publisher.event({**summary, "event": "touchdown" if landed else "not_landed"})
        return summary


def _link_monitor():
    from mavguide.mavlink.monitor import LinkMonitor

    return LinkMonitor(source="node")


# ---------------------------------------------------------------------- CLI
def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Closed-loop Algorithm 1 guidance over MAVLink (offboard).")
    p.add_argument("--connect", default=NodeConfig.connect, help="pymavlink connection string (default %(default)s)")
    p.add_argument("--rate", type=finite_float, default=50.0, help="setpoint rate, Hz (default 50)")
    p.add_argument("--replan-rate", type=finite_float, default=10.0, help="replans per second of sim time (default 10)")
    p.add_argument("--freeze-tgo", type=finite_float, default=GuidanceSettings.freeze_tgo,
                   help="stop replanning below this time to go, s (default %(default)s)")
    p.add_argument("--oracle-wind", type=Path, help="gust profile JSON known to the guidance (as in the paper)")
    p.add_argument("--rf", nargs=3, type=finite_float, default=[0.0, 0.0, 0.0], metavar=("X", "Y", "Z"))
    p.add_argument("--vf", nargs=3, type=finite_float, default=[0.0, 0.0, -0.1], metavar=("VX", "VY", "VZ"))
    p.add_argument("--connect-timeout", type=finite_float, default=NodeConfig.connect_timeout,
                   help="s to wait for the vehicle's heartbeat and state (default %(default)s)")
    p.add_argument("--ack-timeout", type=finite_float, default=NodeConfig.ack_timeout,
                   help="s to wait for each COMMAND_ACK (default %(default)s)")
    p.add_argument("--silence-timeout", type=finite_float, default=NodeConfig.silence_timeout,
                   help="give up after this many s without a message (default %(default)s)")
    p.add_argument("--observer-gain", type=finite_float, default=GuidanceSettings.observer_gain,
                   help="disturbance observer gain in [0, 1]; 0 turns it off (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    t = p.add_argument_group("telemetry (Zenoh)")
    t.add_argument("--vehicle", default="rocket1", help="vehicle name in the keys mavguide/<vehicle>/... (default %(default)s)")
    t.add_argument("--no-telemetry", action="store_true", help="do not publish on Zenoh")
    t.add_argument("--expect-loggers", type=int, default=0, help="wait for this many loggers before flying (default 0)")
    t.add_argument("--logger-timeout", type=finite_float, default=5.0, help="s to wait for them (default 5)")
    t.add_argument("--zenoh-config", metavar="FILE", help="zenoh json5 config file (default: loopback peers)")
    t.add_argument("--zenoh-mode", choices=("peer", "client", "router"), help="zenoh mode")
    t.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT", help="zenoh endpoint to connect to (repeatable)")
    t.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT", help="zenoh endpoint to listen on (repeatable)")
    return p


def config_from_args(args) -> NodeConfig:
    """Validate the parsed flags; raises ValueError with a one-line reason."""
    for name in ("rate", "replan_rate", "connect_timeout", "ack_timeout", "silence_timeout", "logger_timeout"):
        if not getattr(args, name) > 0.0:
            raise ValueError(f"--{name.replace('_', '-')} must be positive")
    if args.expect_loggers < 0:
        raise ValueError("--expect-loggers must be >= 0")
    oracle = None
    if args.oracle_wind is not None:
        try:
            oracle = GustProfile.from_dict(json.loads(args.oracle_wind.read_text()))
        except OSError as exc:
            raise ValueError(f"--oracle-wind: cannot read {args.oracle_wind}: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"--oracle-wind: {args.oracle_wind} is not JSON ({exc.msg}, line {exc.lineno})") from None
    guidance = GuidanceSettings(rf=tuple(args.rf), vf=tuple(args.vf), replan_rate=args.replan_rate,
                                freeze_tgo=args.freeze_tgo, observer_gain=args.observer_gain)
    return NodeConfig(connect=args.connect, rate=args.rate, guidance=guidance, oracle_wind=oracle,
                      connect_timeout=args.connect_timeout, ack_timeout=args.ack_timeout,
                      silence_timeout=args.silence_timeout)


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        return fail(PROG, str(exc))
    log = (lambda _t: None) if args.quiet else None
    try:
        publisher = None if args.no_telemetry else _open_publisher(args)
    except ValueError as exc:  # a bad Zenoh configuration (ConfigError)
        return fail(PROG, str(exc))
    try:
        summary = GuidanceNode(config, publisher=publisher, log=log).run()
    except NodeError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        if args.json:
            print(json.dumps({"event": "summary", "landed": False, "error": str(exc)}))
        return exc.code
    finally:
        if publisher is not None:
            publisher.close()
    if publisher is not None:
        summary["telemetry_queue_high_water"] = publisher.high_water_mark
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        _print_summary(summary)
    if summary["failsafe"]:
        return EXIT_FAILSAFE
    return EXIT_LANDED if summary["landed"] else EXIT_NOT_LANDED


def _open_publisher(args):
    """The Zenoh publisher, open, after waiting for the expected loggers."""
    from mavguide.telemetry.config import ZenohSettings, build_config
    from mavguide.telemetry.publisher import TelemetryPublisher

    settings = ZenohSettings(config_file=args.zenoh_config, mode=args.zenoh_mode,
                             connect=list(args.zenoh_connect), listen=list(args.zenoh_listen))
    publisher = TelemetryPublisher(args.vehicle, build_config(settings), expect_loggers=args.expect_loggers,
                                   wait_timeout=args.logger_timeout)
    if not publisher.open():
        print(f"{PROG}: warning: {args.expect_loggers} logger(s) expected, not seen within "
              f"{args.logger_timeout:g} s; flying anyway", file=sys.stderr)
    return publisher


def _print_summary(summary: dict) -> None:
    def fmt(x):
        return f"{x:.6g}" if isinstance(x, float) and math.isfinite(x) else str(x)

    for key, value in summary.items():
        print(f"{key:<24} {fmt(value)}")
