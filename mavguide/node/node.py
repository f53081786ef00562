"""The guidance node: closed-loop Algorithm 1 over MAVLink (offboard), like a PX4 companion.

The process is :func:`mavguide.node.run.run_node`; this module is its state and I/O.

1. find the vehicle and pin it (:mod:`~mavguide.node.handshake`): one system, one
   address; nobody else is answered;
2. stream SET_POSITION_TARGET_LOCAL_NED acceleration setpoints, switch to offboard
   and arm, each step confirmed by an ACK or by the vehicle's heartbeat;
3. fly (:mod:`~mavguide.node.flight`): on every new state, replan when due and send
   the command for the step it will be applied on (the link's delay measured from
   the vehicle's ``sp_ms`` echo, or by TIMESYNC); every setpoint echoes the state's
   ``time_boot_ms`` (lockstep); setpoints stop when the vehicle has not been heard for
   the blind timeout, so a blind node cannot hold the vehicle in offboard;
4. at touchdown judge the landing (:mod:`~mavguide.node.verdict`) and summarise.

Scenario time: plant_sim sends a NAMED_VALUE_FLOAT ``scen_t`` with each state; a vehicle
without it gets t = 0 at the first state seen armed in offboard (a multicopter: once settled).
A standard vehicle (PX4: no ``scen_t``/``sp_ms``) is flown by standard MAVLink alone
(:mod:`~mavguide.node.standard`, docs/px4.md): TIMESYNC for the clock and the link's delay,
a multicopter (by its HEARTBEAT type) as PX4 flies one, any other on acceleration setpoints.
"""
from __future__ import annotations

import contextlib
import dataclasses
import statistics
import sys
import time
from collections import deque
from typing import Any

import numpy as np

from mavguide.guidance.closed_loop.law import ClosedLoopGuidance
from mavguide.mavlink.vocabulary import (
    FRAME_LOCAL_NED,
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_ONBOARD_CONTROLLER,
    TYPE_MASK_ACCEL,
)
from mavguide.model.frames import control_to_setpoint_ned
from mavguide.model.physics import Environment
from mavguide.node import descent
from mavguide.node.config import NodeConfig
from mavguide.node.exits import EXIT_NO_PLAN, EXIT_REFUSED, EXIT_SILENT, NodeError
from mavguide.node.health import Health
from mavguide.node.link import NodeLink, Received
from mavguide.node.plan_fields import plan_fields
from mavguide.node.px4_rules import MAX_DISTURBANCE, TYPE_MASK_POSITION, decoupled
from mavguide.node.timesync import MAX_LEAD, TimeSync
from mavguide.node.view import Change, Repeat, State, Status, VehicleView

__all__ = ["GuidanceNode"]

ISSUED_KEPT = 256  # commands remembered by the stamp they answered (for the vehicle's sp_ms echo)
LAG_SAMPLES = 25  # link-lag measurements in the running median
TIMESYNC_PERIOD = 0.25  # s wall between our TIMESYNC requests (standard vehicles)
HISTORY = 4096  # states of the landing kept (the touchdown's witness is among them)


class GuidanceNode:
    """The guidance process: one pinned MAVLink link, one closed-loop guidance law.

    Parameters
    ----------
    config : NodeConfig
    link : NodeLink
        The open link (:func:`~mavguide.node.link.open_link`); the node closes it.
    publisher : object, optional
        Telemetry sink with ``state/setpoint/plan/event(dict)``, ``publish_json`` and
        ``mavlink(name, bytes)`` methods (e.g. the Zenoh TelemetryPublisher).
    log : callable
        Progress lines (stderr by default).
    """

    def __init__(self, config: NodeConfig, link: NodeLink, publisher=None, log=None):
        self.cfg = config
        gusts = {} if config.oracle_wind is None else {"gusts": config.oracle_wind}
        self.env = Environment(vehicle=config.vehicle, wind_model=config.wind_model, **gusts)
        self.guidance = ClosedLoopGuidance(config.guidance, self.env)
        self.pad = np.asarray(config.guidance.rf, dtype=float)  # the target on the ground
        self.standard = False  # flown by standard MAVLink alone (no scen_t / sp_ms)
        self.multicopter = False  # a standard multicopter: climb, velocity descent, PX4's tilt law
        self.resting = False  # touched down (a standard vehicle): answered with no thrust until it disarms
        self.timesync = TimeSync()
        self._last_timesync = 0.0
        self.climb_target: np.ndarray | None = None  # NED position setpoint while climbing to the start
        self.velocity_descent = False  # the last decimetres, on a velocity setpoint
        self.descent_hold_ms: int | None = None  # the descent's start while it holds its height off the pad
        self.crawl_since_ms: int | None = None  # time_boot_ms the descent's last metre began (descent.py)
        self.flown: deque[tuple[float, np.ndarray, np.ndarray, bool]] = deque(maxlen=HISTORY)  # (t, r, v, planned)
        self.false_landings = 0  # ON_GROUND reports the measured state contradicted
        self.publisher = publisher
        started = time.monotonic()
        self.log = log or (lambda text: print(f"[node {time.monotonic() - started:6.2f} s] {text}",
                                              file=sys.stderr, flush=True))
        self.view = VehicleView()
        self.monitor = _link_monitor() if publisher is not None else None
        self.link = link
        self.setpoints_sent = 0
        self.events: list[dict] = []
        self.last_flight_state: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, r, v) last flown
        self.flying = False
        self._t_zero_ms: int | None = None  # time_boot_ms of scenario t = 0 (vehicles without scen_t)
        self._answered_ms: int | None = None
        self._answered_flying = False  # whether the frame answered last was answered as flown
        self._answered_wall: float | None = None  # wall time a new state was last answered
        self._last_setpoint: Any = None
        self._last_sent_wall = 0.0
        self._last_heartbeat = 0.0
        self._last_heard = time.monotonic()
        self._previous_state_t: float | None = None
        self._previous_state_dt: float | None = None
        self._issued: dict[int, np.ndarray] = {}  # answered time_boot_ms -> a_c sent
        self._lags: deque[float] = deque(maxlen=LAG_SAMPLES)
        self.blind = False
        self.health = Health()

    def close(self) -> None:
        self.link.close()

    def use_standard(self, standard: bool, multicopter: bool = False) -> None:
        """Fly this vehicle by standard MAVLink alone (or with plant_sim's stamps); a standard
        multicopter as PX4 flies one."""
        self.standard, self.multicopter = standard, standard and multicopter
        self.view.partial = not standard and self.guidance.estimator is not None  # it coasts a missing part
        self.view.landed_confirmations = 2 if standard else 1
        kind = "multicopter: position climb, velocity descent" if self.multicopter else "acceleration setpoints only"
        self.log(f"standard MAVLink vehicle ({kind}): TIMESYNC clock, landed_state touchdown" if standard
                 else "plant_sim vehicle: scen_t clock, sp_ms echo")

    def aim(self, origin) -> None:
        """The pad is ``--rf`` from ``origin`` (ENU: where the vehicle stands at start, as measured, or the
        local frame's origin); plans end the terminal height above it, descending at the landing speed,
        and the descent takes it from there."""
        self.pad = np.asarray(self.cfg.guidance.rf, dtype=float) + np.asarray(origin, dtype=float)
        g = self.cfg.guidance
        settings = dataclasses.replace(g, rf=(self.pad[0], self.pad[1], self.pad[2] + self.cfg.terminal_height),
                                       vf=(0.0, 0.0, -self.cfg.landing_speed),
                                       max_disturbance=max(g.max_disturbance, MAX_DISTURBANCE))
        self.guidance = ClosedLoopGuidance(settings, self.env, background=self.standard)

    def start_landing(self) -> None:
        """Scenario time 0 at the current state (the climb's setpoint held until :meth:`first_plan`)."""
        self._t_zero_ms = self.view.time_boot_ms

    @property
    def target(self) -> tuple[int, int]:
        assert self.link.pinned is not None, "no vehicle pinned yet"
        sysid, compid, _ = self.link.pinned
        return sysid, compid

    def wait_for_state(self, on_ground_ok: bool = False) -> None:
        deadline = time.monotonic() + self.cfg.connect_timeout
        while self.view.r_enu is None:
            if time.monotonic() > deadline:
                raise NodeError(f"no LOCAL_POSITION_NED from the vehicle within {self.cfg.connect_timeout:g} s",
                                EXIT_SILENT)
            self.step(0.2)
        assert self.view.r_enu is not None
        if self.view.r_enu[2] <= 0.0 and not on_ground_ok:
            raise NodeError(f"the vehicle is not above the pad (altitude {self.view.r_enu[2]:.3f} m)", EXIT_REFUSED)

    def first_plan(self) -> None:
        """The plan flown from t = 0, from the held initial state; no plan, no flight. A plan searched
        in the background is waited for with the stream going on (a climb's setpoint held meanwhile)."""
        first = self.guidance.update(0.0, self.view.r_enu, self.view.v_enu)
        while first is None and self.guidance.searching:
            streaming = self._last_setpoint is not None  # else nothing streamed yet: nothing to keep up
            if streaming:
                self.step(0.05)
            first = self.guidance.collect(timeout=0.0 if streaming else 0.05)
        assert first is not None  # the first update always plans
        if self.climb_target is not None:  # held at the start meanwhile (at 5x, seconds): the plan starts now
            self.climb_target, self._t_zero_ms = None, self.view.time_boot_ms
        self.publish_plan(first, 0.0)
        self._report_health()
        if self.guidance.plan is None:
            raise NodeError(f"cannot plan a landing from the vehicle's state: {first.message}", EXIT_NO_PLAN)

    # ------------------------------------------------------------------ I/O
    def send(self, msg, to=None) -> None:
        frame = self.link.send(msg, to)
        if frame is not None and self.publisher is not None:
            self.publisher.mavlink(msg.get_type(), frame)

    def heartbeat(self, force: bool = False, to=None) -> None:
        """Our own HEARTBEAT (an onboard controller) at 1 Hz, as a companion computer sends."""
        now = time.monotonic()
        if force or to is not None or now - self._last_heartbeat >= 1.0:
            self._last_heartbeat = now
            self.send(self.link.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 0),
                      to)

    def heard(self) -> None:
        self._last_heard = time.monotonic()
        if self.blind:
            self.blind = False
            self.event("link_restored")

    def silent_for(self) -> float:
        return time.monotonic() - self._last_heard

    def absorb(self, rx: Received) -> Change | None:
        """One message of the pinned vehicle into the view, and out on the telemetry."""
        changed = self.view.absorb(rx.msg, rx.seq)
        if isinstance(changed, Status) and changed.failsafe:
            self.event("failsafe", system_status=self.view.system_status)
        elif rx.msg.get_type() == "STATUSTEXT":
            self.log(f"vehicle: {rx.msg.text}")
        elif rx.msg.get_type() == "TIMESYNC":
            self._timesync(rx.msg)
        if self.publisher is not None and self.monitor is not None:
            self.publisher.mavlink(rx.msg.get_type(), bytes(rx.msg.get_msgbuf()))
            for topic, fields in self.monitor.update(rx.msg, time.time()):
                self.publisher.publish_json(topic, fields)
        return changed

    def _timesync(self, msg) -> None:
        """Answer the vehicle's TIMESYNC request; take its reply to ours."""
        now = time.monotonic_ns()
        if msg.tc1 == 0:
            tc1, ts1 = self.timesync.answer(msg.ts1, now)
            self.send(self.link.mav.timesync_encode(tc1, ts1))
        else:
            self.timesync.reply(msg.tc1, msg.ts1, now)

    def _request_timesync(self, stamp_ms: int | None = None) -> None:
        """A TIMESYNC request, at most every TIMESYNC_PERIOD; sent with the command answering the
        state stamped ``stamp_ms``, its reply measures that command's lead."""
        now = time.monotonic()
        if self.standard and now - self._last_timesync >= TIMESYNC_PERIOD:
            self._last_timesync = now
            tc1, ts1 = self.timesync.request(time.monotonic_ns(), None if stamp_ms is None else stamp_ms / 1000.0)
            self.send(self.link.mav.timesync_encode(tc1, ts1))

    def step(self, timeout: float) -> list[Received]:
        """Receive for up to ``timeout``; answer a new state with a setpoint; keep the stream alive.

        Returns the messages received (for the handshake to look at ACKs).
        """
        received = self.link.receive(min(timeout, 1.0 / self.cfg.rate))
        # What the turn sends leaves as one datagram; what it publishes (packets, setpoint, plan), at once.
        with self.link.together(), contextlib.nullcontext() if self.publisher is None else self.publisher.together():
            self._answer(received)
        return received

    def _answer(self, received: list[Received]) -> None:
        for line in self.link.new_refusals():
            self.log(line)
        state: State | None = None  # the newest new state of these messages
        repeat: Repeat | None = None
        for rx in received:
            self.heard()
            changed = self.absorb(rx)
            if isinstance(changed, State):
                state = changed
                self._record(changed)
            repeat = changed if isinstance(changed, Repeat) else repeat
        self.heartbeat()
        if self.multicopter:
            self._request_timesync()
        now = time.monotonic()
        if state is None and repeat is not None and not self._answered_as_is(repeat.state):
            state = repeat.state
        if state is not None:
            self._answer_state(state)
            self._answered_wall = now
        elif repeat is not None and self._last_setpoint is not None:
            self.send(self._last_setpoint)  # the answer to this frame was lost: send it again
            self._last_sent_wall = now
        elif self._last_setpoint is not None and now - self._last_sent_wall > 1.0 / self.cfg.rate:
            self._keep_alive()
        self._check_silence(now)

    def _keep_alive(self) -> None:
        """Re-send the last setpoint between states (PX4 wants > 2 Hz), unless blind."""
        if self.silent_for() > self.cfg.blind_timeout:
            if not self.blind:
                self.blind = True
                self.event("blind", silent_s=self.silent_for())
                self.log(f"vehicle not heard for {self.cfg.blind_timeout:g} s: setpoints stopped")
            return
        self.send(self._last_setpoint)
        self._last_sent_wall = time.monotonic()

    def _check_silence(self, now: float) -> None:
        if self.silent_for() > self.cfg.silence_timeout:
            raise NodeError(f"vehicle silent for {self.cfg.silence_timeout:g} s", EXIT_SILENT)
        if self._answered_wall is not None and now - self._answered_wall > self.cfg.silence_timeout:
            # Heartbeats may go on (wall clock) while no new state comes: a stalled vehicle.
            raise NodeError(f"no new state from the vehicle for {self.cfg.silence_timeout:g} s "
                            f"(its clock stopped at time_boot_ms {self._answered_ms})", EXIT_SILENT)

    def stream_for(self, seconds: float) -> None:
        """Answer states with setpoints until ``seconds`` of vehicle time passed."""
        start_ms = self.view.time_boot_ms
        assert start_ms is not None
        while (self.view.time_boot_ms or start_ms) - start_ms < seconds * 1000.0:
            self.step(0.05)

    # ------------------------------------------------------------------ the control step
    def scenario_time(self, latch: bool = True) -> float | None:
        """Scenario time of the current state, None before the scenario.

        A vehicle that never stamps ``scen_t`` gets t = 0 at its first state armed in
        offboard (latched then; ``latch=False`` only reads: 0 for a state that would latch).
        """
        view = self.view
        if view.time_boot_ms is None:
            return None
        t = view.scenario_time(view.time_boot_ms)
        if t is not None or view.clock is not None or view.scen_t:
            return t
        if self.multicopter:
            return None if self._t_zero_ms is None else (view.time_boot_ms - self._t_zero_ms) / 1000.0
        if view.armed and view.offboard:
            if self._t_zero_ms is None:
                if not latch:
                    return 0.0
                self._t_zero_ms = view.time_boot_ms
            return (view.time_boot_ms - self._t_zero_ms) / 1000.0
        return None

    def answer_held(self) -> None:
        """Answer the newest state unless it was (one heard before the first plan): a lockstep vehicle
        waits on it. What came meanwhile is read first: the vehicle is heard, a repeat answered."""
        self.step(0.0)
        held, r, v = self.view.time_boot_ms, self.view.r_enu, self.view.v_enu
        if held is not None and r is not None and v is not None and self._answered_ms != held:
            self._answer_state(State(held, r, v))

    def _answer_state(self, state: State) -> None:
        """Answer the newest state (the view's current one) with a command for the step it starts."""
        ms = self._answered_ms = state.time_boot_ms
        if self.multicopter:
            self._measure_lead(ms)
            if self.climb_target is not None:
                self.send_target(TYPE_MASK_POSITION, ms, position=self.climb_target)
                return
            if self.velocity_descent:  # down to the ground, and on it until the vehicle disarms
                descent.descend(self, state)
                return
        elif self.standard:
            self._request_timesync(ms)  # goes with the answer: measures its lead
        if self.resting:
            self.send_setpoint(np.zeros(3), ms, None)  # no thrust, guidance untouched
            return
        t = self.scenario_time()
        # Flying on our commands: the scenario runs and the vehicle is armed in offboard.
        # Otherwise the estimator must not take ignored commands for a disturbance, and the
        # pre-flight setpoint is the plan's first command. A vehicle that stamps scenario
        # time starts it only armed in offboard, so its stamp is the fact to go by: the ACK
        # or heartbeat saying so may be read a frame earlier or later (how the datagrams
        # happen to be batched), and a lockstep flight must not depend on that.
        flying = self._flying(t)
        self._answered_flying = flying
        dt = self._step_length(t if flying else None)
        if flying and t is not None:
            if not self.flying:
                self.guidance.force_replan()  # the first flown state: plan from it, not from the held one
                self.flying = True
                self._record(state)
            if self.multicopter and descent.at_terminal_height(self, t, state):
                descent.descend(self, state)
                return
            lead = self.lag()  # from the frames before this one
            echoed = self.view.setpoint_ms.get(ms)  # the stamp of the command the vehicle says it held
            step_ms = 1000.0 * (self._previous_state_dt or 1.0 / self.cfg.rate)
            if echoed is not None:
                self._lags.append(max((ms - step_ms - echoed) / 1000.0, 0.0))
            a_c, new = self.guidance.answer(t, dt, state.r_enu, state.v_enu, lead=lead,
                                            applied=self._applied(ms, step_ms, echoed))
            if new is not None:
                self.publish_plan(new, new.t0)
            self._report_health()
            self.last_flight_state = (t, *self.guidance.filled(state.r_enu, state.v_enu))
        else:
            a_c = self.guidance.command(0.0, dt)
        self.send_setpoint(a_c, ms, t if flying else None)

    def _record(self, state: State) -> None:
        """Every state of a standard vehicle's landing, answered or not (a busy node answers only the
        newest of those it reads at once): the touchdown's witness is among them."""
        t = self.scenario_time(latch=False) if self.standard and self.flying else None
        if t is None:
            return
        if self.flown and self.flown[-1][0] == t:
            self.flown.pop()  # one state per stamp, the newest
        self.flown.append((t, state.r_enu.copy(), state.v_enu.copy(), not self.velocity_descent))

    def _measure_lead(self, time_boot_ms: int) -> None:
        """The lead of a command sent now, on the vehicle's clock (TIMESYNC)."""
        lead = self.timesync.lead(time_boot_ms / 1000.0, time.monotonic())
        if lead is not None:
            self._lags.append(min(max(lead, 0.0), MAX_LEAD))

    def send_target(self, type_mask: int, time_boot_ms: int, position=None, velocity=None) -> None:
        p = np.zeros(3) if position is None else np.asarray(position, dtype=float)
        v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
        self._last_setpoint = self.link.mav.set_position_target_local_ned_encode(
            time_boot_ms, *self.target, FRAME_LOCAL_NED, type_mask, *p.tolist(), *v.tolist(), 0, 0, 0, 0, 0)
        if self.silent_for() <= self.cfg.blind_timeout:
            self.send(self._last_setpoint)
            self._last_sent_wall = time.monotonic()
            self.setpoints_sent += 1
        if self.publisher is not None:
            self.publisher.publish_json("setpoint", {
                "t": time_boot_ms / 1000.0, "type_mask": type_mask, "coordinate_frame": FRAME_LOCAL_NED,
                "position_ned": p.tolist(), "velocity_ned": v.tolist(), "scenario_t": self.scenario_time(latch=False)})

    def _flying(self, t: float | None) -> bool:
        """A standard vehicle's ON_GROUND counts once the measured state agrees (flight.py: ``resting``).
        A stamped vehicle that left offboard in flight flies its own failsafe, not our commands."""
        view = self.view
        stamped, grounded = view.clock is not None, view.on_ground and not self.standard
        left = self.flying and not view.offboard
        return t is not None and not grounded and not left and (stamped or (view.armed and view.offboard))

    def _answered_as_is(self, state: State) -> bool:
        """Whether a re-sent frame was answered as it stands. The vehicle re-sends the frame it
        waits on after arming, now stamped as the scenario's start: an answer made before, as
        a pre-flight frame, must be made again as the first flown one."""
        if self._answered_ms != state.time_boot_ms:
            return False
        return self._answered_flying or not self._flying(self.scenario_time(latch=False))

    def _report_health(self) -> None:
        """Events for the plans leaving the thrust bounds and coming back, and for the sources lost."""
        for name, data, line in self.health.changes(self.guidance):
            self.event(name, **data)
            if line:
                self.log(line)

    def _applied(self, time_boot_ms: int, step_ms: float, echoed: int | None) -> np.ndarray | None:
        """The command the vehicle held over the step (``step_ms`` long) that ended at this frame: the one it
        echoes (``echoed``, its ``sp_ms``), else (a standard rocket) the newest that had reached it by the lead."""
        if echoed is not None:
            return self._issued.get(echoed)
        if not self.standard or self.multicopter:
            return None
        reached = [ms for ms in self._issued if ms + 1000.0 * self.lag() <= time_boot_ms - step_ms + 0.5]
        return self._issued[reached[-1]] if reached else None

    def lag(self) -> float:
        """The link's delay in vehicle time: how much later than in lockstep a command is applied."""
        if self.standard and not self.multicopter:
            leads = self.timesync.leads
            return min(max(statistics.median(leads), 0.0), MAX_LEAD) if leads else 0.0
        return statistics.median(self._lags) if self._lags else 0.0

    def _step_length(self, t: float | None) -> float:
        """How long this command will be held: the vehicle's state interval as measured
        (its step in lockstep), else the setpoint period."""
        dt = 1.0 / self.cfg.rate
        if t is not None and self._previous_state_t is not None:
            measured = t - self._previous_state_t
            if 1e-4 <= measured <= 0.5:
                dt = measured
                self._previous_state_dt = dt
        self._previous_state_t = t
        return dt

    def send_setpoint(self, a_c, time_boot_ms: int, t: float | None) -> None:
        a_sp = control_to_setpoint_ned(a_c)
        if self.multicopter:
            a_sp = decoupled(a_sp)
        self._last_setpoint = self.link.mav.set_position_target_local_ned_encode(
            time_boot_ms, *self.target, FRAME_LOCAL_NED, TYPE_MASK_ACCEL, 0, 0, 0, 0, 0, 0, *a_sp.tolist(), 0, 0)
        self._issued[time_boot_ms] = np.asarray(a_c, dtype=float)
        while len(self._issued) > ISSUED_KEPT:
            self._issued.pop(next(iter(self._issued)))
        if self.silent_for() <= self.cfg.blind_timeout:
            self.send(self._last_setpoint)
            self._last_sent_wall = time.monotonic()
            self.setpoints_sent += 1
        if self.publisher is not None:
            self.publisher.publish_json("setpoint", {
                "t": time_boot_ms / 1000.0, "a_ned": a_sp.tolist(), "type_mask": TYPE_MASK_ACCEL,
                "coordinate_frame": FRAME_LOCAL_NED, "scenario_t": t, "a_c_enu": np.asarray(a_c).tolist()})

    def event(self, name: str, **data) -> None:
        t = None if self.view.time_boot_ms is None else self.view.time_boot_ms / 1000.0
        event = {"event": name, "t": t, "scenario_t": self.scenario_time(latch=False), "wall": time.time(), **data}
        self.events.append(event)
        if self.publisher is not None:
            self.publisher.publish_json("event", event)

    def publish_plan(self, plan, t: float) -> None:
        if not plan.success:
            fallback = "flying the last good plan" if self.guidance.plan is not None else "no plan to fly"
            self.log(f"plan failed at t={t:.2f} s: {plan.message} ({fallback})")
        if self.publisher is not None:
            self.publisher.publish_json("plan", plan_fields(plan, t, self.view.time_boot_ms or 0))


def _link_monitor():
    from mavguide.mavlink.monitor import LinkMonitor

    return LinkMonitor(source="node")
