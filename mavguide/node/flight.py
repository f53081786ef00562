"""The flight: answer every state until touchdown, then judge the landing.

After touchdown the node keeps listening (without answering) until the vehicle reports
itself disarmed on the ground, so the telemetry and the logs hold the flight's end.

The flight ends with a verdict (:mod:`~mavguide.node.verdict`) when the vehicle
reports it is on the ground; with a NodeError when it leaves the flight first
(disarmed, or out of offboard and not taken back: :mod:`~mavguide.node.resume`), goes
silent, or the terminal descent runs longer than its timeout (the node then stops
sending, and the vehicle's own setpoint-loss failsafe takes over). When no safe landing
is left (:mod:`~mavguide.node.abort`) it brakes to the ground, and the verdict says so.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from mavguide.node import standard
from mavguide.node.abort import AbortWatch
from mavguide.node.exits import EXIT_ABORTED, EXIT_CRASHED, EXIT_FAILSAFE, EXIT_LANDED, EXIT_NOT_LANDED, NodeError
from mavguide.node.node import GuidanceNode
from mavguide.node.resume import Resume
from mavguide.node.verdict import ABORTED, CRASHED, LANDED, Touchdown, judge
from mavguide.node.view import State

__all__ = ["fly", "exit_code"]

#: Wall time to wait, once the vehicle looks out of the flight, for a touchdown that explains it
#: (at touchdown the vehicle disarms; with reordering its heartbeat can come before the report).
EXPLAIN_WAIT = 0.5
#: Wall time to keep forwarding the vehicle's messages after touchdown, until it reports itself
#: disarmed and on the ground (the logs then hold the flight's end, as log tools expect it):
#: more than its auto-disarm delay in real time (COM_DISARM_LAND, 2 s) ...
END_WAIT = 3.0
#: ... and then a little longer, for the touchdown STATUSTEXT sent with them (not for a vehicle that
#: answers at once, a lockstep one: what it sends with a change leaves in the change's datagram).
END_LINGER = 0.2


def fly(node: GuidanceNode) -> dict:
    """Fly to touchdown; returns the summary (``outcome`` landed / crashed / not landed / aborted)."""
    terminal_start = None
    watch, resume = AbortWatch(), Resume()
    while True:
        node.step(0.05)
        watch.check(node)
        view = node.view
        if _touched_down(node):
            return _aborted(_finish(node, touched_down=True), watch)
        problem = _out_of_flight(node)
        if problem is not None:
            _wait_for_touchdown(node, EXPLAIN_WAIT)
            if _touched_down(node):
                return _aborted(_finish(node, touched_down=True), watch)
            if node.cfg.take_back and resume.take_back(node, problem):
                continue
            raise NodeError(f"{problem} at t={node.scenario_time(latch=False)} s; not landed", EXIT_FAILSAFE)
        t = node.scenario_time(latch=False)
        if t is None or view.r_enu is None:
            continue
        if t > node.cfg.max_flight_time:
            return _aborted(_finish(node, touched_down=False), watch)
        altitude = _altitude(node)
        if (node.guidance.terminal_steps or node.velocity_descent) and terminal_start is None:
            terminal_start = t
            if not node.velocity_descent:
                node.event("terminal_descent", altitude=altitude)
                node.log(f"plan ran out {altitude:.3g} m above the pad: terminal descent")
        if terminal_start is not None and t - terminal_start > node.cfg.terminal_timeout:
            node.event("abort", reason="terminal descent timeout")
            raise NodeError(f"aborted: the terminal descent did not reach the ground within "
                            f"{node.cfg.terminal_timeout:g} s (altitude {altitude:.3g} m)", EXIT_ABORTED)


def _aborted(summary: dict, watch: AbortWatch) -> dict:
    """The summary of an aborted flight: outcome ``aborted`` unless it landed all the same, and the
    verdict naming the cause before the touchdown's figures."""
    if watch.reason is None:
        return summary
    outcome = summary["outcome"] if summary["outcome"] == LANDED else ABORTED
    return {**summary, "outcome": outcome, "abort_reason": watch.reason,
            "verdict_reason": f"aborted, {watch.reason}; {summary['verdict_reason']}"}


def _altitude(node: GuidanceNode) -> float:
    """The altitude last flown on: measured, or estimated where the measurement is missing or refused."""
    if node.last_flight_state is not None and node.view.partial:
        return float(node.last_flight_state[1][2])
    assert node.view.r_enu is not None
    return float(node.view.r_enu[2])


def _touched_down(node: GuidanceNode) -> bool:
    """plant_sim: its ON_GROUND or touchdown report; a standard vehicle: ON_GROUND that the measured
    state agrees with (:func:`~mavguide.node.standard.landed`)."""
    if node.standard:
        return standard.landed(node)
    return node.view.on_ground or "td_t" in node.view.touchdown


def _out_of_flight(node: GuidanceNode) -> str | None:
    view = node.view
    if not view.armed:
        return "the vehicle disarmed in flight"
    if not view.offboard:
        return f"the vehicle left the offboard mode (custom_mode {view.custom_mode})"
    if view.failsafe:
        return f"the vehicle reports a failsafe (system_status {view.system_status})"
    return None


def _wait_for_touchdown(node: GuidanceNode, seconds: float) -> None:
    """Listen (without answering: a lockstep vehicle stays where it is) for a touchdown that
    explains why the vehicle looks out of the flight."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not _touched_down(node):
        for rx in node.link.receive(0.05):
            node.heard()
            node.absorb(rx)


def _wait_for_report(node: GuidanceNode) -> None:
    """The vehicle's touchdown report may trail the landed state (and be lost): it repeats it."""
    deadline = time.monotonic() + node.cfg.report_wait
    while Touchdown.from_report(node.view.touchdown) is None and time.monotonic() < deadline:
        node.step(0.05)


def _wait_for_rest(node: GuidanceNode) -> None:
    """Until the vehicle is disarmed on the ground, answer its states with a setpoint that leaves
    the guidance alone (a lockstep vehicle steps on to its auto-disarm), so its last messages
    (disarmed heartbeat, ON_GROUND, the touchdown text) reach the telemetry. A vehicle not heard
    for the blind timeout has gone (it is heard every step while it is there): no wait for it."""
    deadline = time.monotonic() + END_WAIT
    while time.monotonic() < deadline and node.silent_for() <= node.cfg.blind_timeout:
        if not node.view.armed and node.view.on_ground:
            if node.link.answers_at_once:
                break
            deadline = min(deadline, time.monotonic() + END_LINGER)
        for rx in node.link.receive(0.05):
            node.heard()
            changed = node.absorb(rx)
            if isinstance(changed, State) and node.view.armed:
                node.send_setpoint(np.zeros(3), changed.time_boot_ms, None)  # no thrust, guidance untouched


def _finish(node: GuidanceNode, touched_down: bool) -> dict:
    if node.standard:
        return _finish_standard(node, touched_down)
    if touched_down:
        _wait_for_report(node)
        _wait_for_rest(node)
    guidance, view = node.guidance, node.view
    report = Touchdown.from_report(view.touchdown)
    measured = None
    if node.last_flight_state is not None:
        t, r, v = node.last_flight_state
        measured = Touchdown.from_state(t, r, v, guidance.rf, guidance.vf)
    if "td_t" in view.touchdown:
        guidance.finish(view.touchdown["td_t"])  # the last, partial step
    verdict = judge(touched_down, report, measured, node.cfg.bounds)
    return _summary(node, verdict)


def _finish_standard(node: GuidanceNode, touched_down: bool) -> dict:
    """A standard vehicle's end: ON_GROUND seen, the vehicle disarms itself; the figures are the
    measured state at ground contact (the vehicle reports none)."""
    node.resting = True  # no more thrust from the guidance
    disarmed = standard.wait_for_disarm(node) if touched_down else False
    if touched_down and not disarmed:
        node.log(f"the vehicle did not disarm itself within {node.cfg.disarm_wait:g} s of touchdown")
    measured = None
    witness = standard.touchdown_state(node) if node.multicopter else standard.contact_state(node)
    if witness is not None:
        t, r, v = witness
        measured = Touchdown.from_state(t, r, v, node.pad, node.cfg.guidance.vf)
        node.guidance.finish(t)
    verdict = judge(touched_down, None, measured, node.cfg.bounds)
    if verdict.touchdown is not None and touched_down:
        when = "at ground contact" if node.multicopter else "before ground contact"
        verdict = dataclasses.replace(verdict, source=f"node: LOCAL_POSITION_NED {when} "
                                                      "(the vehicle reported ON_GROUND)")
    ts = node.timesync
    # where the vehicle's own estimate had it at the contact (against a simulator's truth: the estimate's error)
    offset = None if witness is None else (witness[1] - node.pad).tolist()
    return {**_summary(node, verdict), "touchdown_offset_enu": offset, "vehicle_disarmed": disarmed,
            "timesync_rtt_s": ts.rtt,
            "timesync_clock_rate": ts.rate, "state_clock_rate": ts.state_rate, "timesync_replies": ts.replies,
            "timesync_rejected": ts.rejected,
            "landed_flickers": node.view.landed_flickers, "false_landings": node.false_landings,
            "clock_jumps": node.view.clock_jumps, **_descent_figures(node)}


def _descent_figures(node: GuidanceNode) -> dict:
    """Where the plans handed over to the velocity descent (distance from the pad, speed), how
    long it held its height before going down and the velocity bias it found then, and where the
    crawl's height came from (None: it never did)."""
    events = {e["event"]: e for e in node.events}
    start, down, crawl = (events.get(name, {}) for name in ("velocity_descent", "descent_down", "descent_crawl"))
    return {"terminal_distance": start.get("distance"), "terminal_speed": start.get("speed"),
            "descent_hold_s": down.get("held_s"), "velocity_bias_enu": down.get("velocity_bias_enu"),
            "crawl_source": crawl.get("source")}


def _summary(node: GuidanceNode, verdict) -> dict:
    guidance, view = node.guidance, node.view
    summary = {
        "event": "summary", **verdict.fields(), **guidance.stats.summary(),
        "vehicle_type": "px4" if node.standard else "plant_sim", "multicopter": node.multicopter,
        "setpoints_sent": node.setpoints_sent, "terminal_steps": guidance.terminal_steps,
        "link_lag_s": node.lag(), "failsafe": any(e["event"] == "failsafe" for e in node.events),
        "offboard_resumes": sum(e["event"] == "offboard_resumed" for e in node.events),
        "link": vars(node.link.counters).copy(), "rejected_measurements": view.rejected,
        "partial_states": view.partial_states, **_estimator_counts(guidance),
        "vehicle_report": dict(view.touchdown),
    }
    if guidance.stats.last_failure:
        summary["last_plan_failure"] = guidance.stats.last_failure
    node.event({LANDED: "touchdown", CRASHED: "crashed"}.get(verdict.outcome, "not_landed"), **verdict.fields())
    node.log(f"{verdict.outcome}: {verdict.reason} (figures from the {verdict.source})")
    return summary


def _estimator_counts(guidance) -> dict:
    """Per measured source, the frames it was missing and refused by the innovation gate."""
    est = guidance.estimator
    if est is None:
        return {}
    return {"measurements_missing": dict(est.missing), "measurements_refused": dict(est.refused),
            "thrust_gain": est.thrust_gain, "estimator_restarts": est.restarts}


def exit_code(summary: dict) -> int:
    """The exit code of a finished flight."""
    if summary["outcome"] == LANDED:
        return EXIT_LANDED
    if summary["outcome"] == CRASHED:
        return EXIT_CRASHED
    if summary["outcome"] == ABORTED:
        return EXIT_ABORTED
    return EXIT_NOT_LANDED
