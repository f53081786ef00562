"""A standard MAVLink vehicle (PX4) from the ground to the start of the landing, and its end.

A multicopter (by its HEARTBEAT type) is flown as PX4 flies one (below). Any other vehicle
(a rocket) is flown on acceleration setpoints alone, from its state in the air when the node
starts: the plans from the measured state, the guidance's own terminal descent, touchdown
when it reports ON_GROUND near the ground (:func:`landed`), the figures from the last state
measured before it came to rest there (:func:`contact_state`), the end by its auto-disarm.

PX4's offboard rules, as the node keeps them: setpoints are streamed for more than a
second (of the vehicle's clock) before OFFBOARD is requested; every setpoint is a
SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED; the stream goes on at the
setpoint rate whether or not a state came (PX4's COM_OF_LOSS_T, 1 s by default).

1. :func:`take_off`: a vehicle standing on the ground stands on the pad (``--rf`` is taken
   from there): its measured position there is the pad's (PX4's estimate of it sits some
   decimetres off the true one, in height as well); stream a position setpoint at the start
   point, enter offboard, arm, climb there on PX4's position control and hover until
   settled; scenario time 0 is that state, and the plans are made from it;
2. the flight (:mod:`~mavguide.node.flight`) flies the plans on acceleration setpoints
   to the terminal height and the last decimetres on a velocity setpoint;
3. :func:`wait_for_disarm`: after the vehicle reports ON_GROUND, keep the descent
   setpoint streaming until the vehicle disarms itself (PX4's COM_DISARM_LAND).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from mavguide.guidance.closed_loop.law import ClosedLoopGuidance
from mavguide.mavlink.vocabulary import MAV_LANDED_STATE_ON_GROUND
from mavguide.model.frames import enu_to_ned
from mavguide.node import handshake
from mavguide.node.descent import final_speed
from mavguide.node.exits import EXIT_ABORTED, EXIT_FAILSAFE, EXIT_REFUSED, NodeError
from mavguide.node.node import GuidanceNode

__all__ = ["take_off", "wait_for_disarm", "touchdown_state", "contact_state", "ON_GROUND_HEIGHT"]

ARRIVED = 1.0  # m from the start point ...
SETTLED_SPEED = 0.3  # m/s ... at most this fast ...
SETTLE_TIME = 2.0  # s of vehicle time ... for this long: the landing starts
ON_GROUND_HEIGHT = 0.5  # m: a vehicle this close to the ground's measured height stands on it
STEADY_TIME = 0.5  # s of vehicle time at it: the descent holds the landing speed
DROP = 0.5  # m down since the descent began: it holds the landing speed (PX4's vertical speed estimate is noisy)
WINDOW = 1.0  # s of vehicle time before the contact: its fastest descent is the touchdown's
IMPACT_WINDOW = 3.0  # s of vehicle time before a descent that met the ground before it began
STANDARD_STREAM = 1.5  # s of vehicle time of setpoints before OFFBOARD is requested
REST_SPEED = 0.05  # m/s: a vehicle near the ground this slow stands on it
#: A vehicle clock this many times faster than ours (a simulator's speed factor): the plans leave out the
#: bounds. Searched off the setpoint loop (:mod:`~mavguide.guidance.closed_loop.background`), a bounded
#: plan still takes 0.2-2 s of wall time on two shared cores, 1-10 s of the vehicle's at speed factor 5:
#: a landing there flew its first plan nearly open loop (4-26 plans in all; 4 flights, 1.2-18 m off the pad).
FAST_CLOCK = 1.5


def take_off(node: GuidanceNode) -> None:
    """From the ground (or a hover) to the start point, settled there; scenario time 0 then."""
    view, cfg = node.view, node.cfg
    assert view.r_enu is not None
    standing = view.landed_state == MAV_LANDED_STATE_ON_GROUND
    node.aim(view.r_enu.copy() if standing else np.zeros(3))
    if cfg.start is None:
        if standing:
            raise NodeError("the vehicle stands on the ground: give --start X Y Z to climb to first", EXIT_REFUSED)
        start = view.r_enu.copy()
    else:
        start = np.asarray(cfg.start, dtype=float) + node.pad
    node.climb_target = enu_to_ned(start)
    node.log(f"climbing to ({start[0]:.1f}, {start[1]:.1f}, {start[2]:.1f}) m ENU on position setpoints")
    handshake.enter_offboard(node, stream=max(cfg.stream_before_offboard, STANDARD_STREAM))
    node.event("offboard")
    _settle(node, start)
    _unbounded_if_fast(node)
    node.start_landing()
    node.log(f"settled at {np.round(view.r_enu, 2).tolist()} m: the landing starts")


def _unbounded_if_fast(node: GuidanceNode) -> None:
    settings = node.guidance.settings
    if settings.engine.bounded and node.timesync.rate > FAST_CLOCK:
        engine = dataclasses.replace(settings.engine, thrust_min=0.0, thrust_max=0.0, tilt_max_deg=0.0)
        node.guidance = ClosedLoopGuidance(dataclasses.replace(settings, engine=engine), node.env)
        node.log(f"the vehicle's clock runs {node.timesync.rate:.1f}x ours: plans without the thrust and tilt "
                 "bounds (a bounded search would take seconds of its time)")


def _settle(node: GuidanceNode, start: np.ndarray) -> None:
    view, cfg = node.view, node.cfg
    assert view.time_boot_ms is not None
    begin = view.time_boot_ms
    settled_since: int | None = None
    while True:
        node.step(0.05)
        assert view.r_enu is not None and view.v_enu is not None and view.time_boot_ms is not None
        if not (view.armed and view.offboard):
            raise NodeError(f"the vehicle left the climb (armed {view.armed}, custom_mode {view.custom_mode})",
                            EXIT_FAILSAFE)
        near = np.linalg.norm(view.r_enu - start) <= ARRIVED and np.linalg.norm(view.v_enu) <= SETTLED_SPEED
        if not near:
            settled_since = None
        elif settled_since is None:
            settled_since = view.time_boot_ms
        elif view.time_boot_ms - settled_since >= SETTLE_TIME * 1000.0:
            return
        if view.time_boot_ms - begin > cfg.climb_timeout * 1000.0:
            raise NodeError(f"the vehicle did not settle at the start point within {cfg.climb_timeout:g} s "
                            f"(at {np.round(view.r_enu, 1).tolist()} m)", EXIT_ABORTED)


def landed(node: GuidanceNode) -> bool:
    """The vehicle says ON_GROUND (twice in a row) and the measured state agrees: near the ground
    (a rocket: up to the terminal height, its state may still be that of a hard touchdown; a
    multicopter: below half of it, and slow, so that a report while it hovers at the terminal
    height over the pad is no touchdown, PX4's height estimate drifting less than that). A
    multicopter going down on its descent setpoint must also have stopped (slower than half the
    crawl speed): PX4 sped up on a busy machine reports ON_GROUND from the hover on, and its
    height estimate may sit half a metre low, while the vehicle is still metres up and going down.
    An ON_GROUND report the state contradicts is counted and not believed."""
    view = node.view
    if not view.on_ground or view.r_enu is None or view.v_enu is None:
        return False
    above = node.cfg.terminal_height * (0.5 if node.multicopter else 1.0)
    near = view.r_enu[2] - node.pad[2] <= ON_GROUND_HEIGHT + above
    if near and (not node.multicopter or _at_rest(node, view.v_enu)):
        return True
    node.false_landings += 1
    view.landed_reports = 0  # wait for new reports
    return False


def _at_rest(node: GuidanceNode, v_enu: np.ndarray) -> bool:
    """A multicopter's measured velocity allows it to stand on the ground (see :func:`landed`): slow,
    and on the descent down a stop after it went down at half the crawl speed (the first states
    of the descent are slow too); or PX4 disarmed it, its own land detection held."""
    if np.linalg.norm(v_enu) >= 1.0:
        return False
    if not (node.velocity_descent and node.descent_hold_ms is None) or not node.view.armed:
        return True
    half = 0.5 * final_speed(node.cfg.landing_speed)
    down = _down_since(node)
    went_down = any(-s[2][2] >= half for s in node.flown if down is None or s[0] >= down)
    return bool(went_down and -v_enu[2] < half)


def touchdown_state(node: GuidanceNode) -> tuple[float, np.ndarray, np.ndarray] | None:
    """The touchdown's measured state, judged conservatively, from the states up to the vehicle's
    ON_GROUND report. The contact is the first stop (slower than half the crawl speed) after the
    descent, its hold over the pad done, went down at half the crawl speed or faster for
    :data:`STEADY_TIME` or by :data:`DROP` (not a transient of PX4 braking the plan's arrival); with
    no such stop, the last state going down that fast. The witness is the fastest-descending state
    of the :data:`WINDOW` before the contact. A descent that never went down met the ground before
    it or while it held over the pad: the witness is then the fastest descent from the descent's
    start to the end, and from :data:`IMPACT_WINDOW` before it (the plan's arrival may have been
    the impact) unless the vehicle was measured in the air for :data:`IMPACT_WINDOW` after it.
    (PX4's height estimate is no guide to the contact itself: it drifts by up to a metre in these
    flights, and wanders on the ground.)"""
    states = _until_ground(node)
    if not states:
        return node.last_flight_state
    speed = final_speed(node.cfg.landing_speed)
    first = next((i for i, s in enumerate(states) if not s[3]), len(states) - 1)  # the descent's first
    begin = _going_down(node, states, first)
    contact = _contact(states, begin, speed)
    if contact is not None:
        since = states[contact][0] - WINDOW
    else:  # never went down: from the descent's start, or the seconds before it
        contact, since = len(states) - 1, states[first][0]
        if not _airborne_after(node, states, first):
            since -= IMPACT_WINDOW
    window = [s for s in states[:contact + 1] if s[0] >= since]
    t, r, v, _ = max(window, key=lambda s: -s[2][2])
    return t, r, v


def _airborne_after(node: GuidanceNode, states: list, first: int) -> bool:
    """Whether the vehicle was measured in the air for :data:`IMPACT_WINDOW` after the descent's
    start ``first``: then the plan's arrival before it was no impact."""
    aloft = [s[0] for s in states[first:] if s[1][2] - node.pad[2] > ON_GROUND_HEIGHT]
    return bool(aloft) and aloft[-1] - states[first][0] >= IMPACT_WINDOW


def _contact(states: list, begin: int, speed: float) -> int | None:
    """The contact of a descent going down from ``begin`` (:func:`touchdown_state`); None if it never went down."""
    steady_since, held, last_down = None, False, None
    for i in range(begin, len(states)):
        t, down = states[i][0], -states[i][2][2]
        held = held or states[begin][1][2] - states[i][1][2] >= DROP  # went down, however noisy its speed
        if down >= 0.5 * speed:
            last_down = i
            steady_since = t if steady_since is None else steady_since
            held = held or t - steady_since >= STEADY_TIME
        else:
            steady_since = None
            if held:
                return i
    return last_down


def _until_ground(node: GuidanceNode) -> list:
    """The landing's states up to the first of the ON_GROUND reports believed (those after it stand on
    the ground: a report delayed behind them must not make a stop of the touchdown)."""
    view, states = node.view, list(node.flown)
    now = node.scenario_time(latch=False)
    if view.ground_since_ms is not None and view.time_boot_ms is not None and now is not None:
        since = now - (view.time_boot_ms - view.ground_since_ms) / 1000.0
        states = [s for s in states if s[0] <= since + 1e-9] or states
    return states


def contact_state(node: GuidanceNode) -> tuple[float, np.ndarray, np.ndarray] | None:
    """A rocket's touchdown witness: the last state measured up to the first of the ON_GROUND reports
    believed that does not stand on the ground."""
    states = _until_ground(node)
    moving = [s for s in states if np.linalg.norm(s[2]) >= REST_SPEED or s[1][2] - node.pad[2] > ON_GROUND_HEIGHT]
    if not (moving or states):
        return node.last_flight_state
    t, r, v, _ = (moving or states)[-1]
    return t, r, v


def _down_since(node: GuidanceNode) -> float | None:
    """Scenario time the descent left its hold over the pad and went down (None: not yet)."""
    return next((e["scenario_t"] for e in node.events if e["event"] == "descent_down"), None)


def _going_down(node: GuidanceNode, states: list, first: int) -> int:
    """The first state of the descent down: after its hold over the pad (the hold's stop is no
    contact); none (the end) when the vehicle stood on the ground still holding."""
    if node.descent_hold_ms is not None:
        return len(states)
    down = _down_since(node)
    if down is None:
        return first
    return next((i for i in range(first, len(states)) if states[i][0] >= down), len(states))


def wait_for_disarm(node: GuidanceNode) -> bool:
    """Stream the descent setpoint until the vehicle disarms itself; whether it did within the wait."""
    view = node.view
    assert view.time_boot_ms is not None
    begin = view.time_boot_ms
    deadline = time.monotonic() + node.cfg.disarm_wait + node.cfg.silence_timeout
    while view.armed:
        node.step(0.05)
        if view.time_boot_ms - begin > node.cfg.disarm_wait * 1000.0 or time.monotonic() > deadline:
            return False
    return True
