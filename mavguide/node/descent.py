"""A standard multicopter's last metres, as PX4 flies them: held at the plans' end height over the
pad on a position setpoint until it is over the pad (:func:`~mavguide.node.px4_rules.over_pad`,
judged on the mean of the last :data:`OVER_PAD_WINDOW` of states: PX4's estimate wanders), then down at the
landing speed on a velocity setpoint, its horizontal position held over the pad by the vehicle.
The hold is on the height, not on a vertical speed of 0: PX4's vertical speed estimate is biased
by a decimetre per second near the ground, and a vehicle held at 0 on it sank to the ground in 20 s."""
from __future__ import annotations

from itertools import takewhile
from typing import TYPE_CHECKING

import numpy as np

from mavguide.model.frames import enu_to_ned
from mavguide.node.px4_rules import TYPE_MASK_DESCENT, TYPE_MASK_POSITION, over_pad
from mavguide.node.view import State

if TYPE_CHECKING:
    from mavguide.node.node import GuidanceNode

__all__ = ["at_terminal_height", "descend"]

OVER_PAD_WINDOW = 1.0  # s of vehicle time


def at_terminal_height(node: GuidanceNode, t: float, state: State) -> bool:
    """Whether the velocity descent starts (and start it): at the plans' end height, or the plan has run out."""
    height = state.r_enu[2]
    if height > node.guidance.rf[2] and node.guidance.time_to_go(t + node.lag()) > 0.0:
        return False
    node.velocity_descent, node.descent_hold_ms = True, state.time_boot_ms
    off, speed = float(np.hypot(*(state.r_enu - node.pad)[:2])), float(np.linalg.norm(state.v_enu))
    node.event("velocity_descent", altitude=float(height - node.pad[2]), distance=off, speed=speed)
    node.log(f"{height - node.pad[2]:.2f} m above the pad, {off:.2f} m off it at {speed:.2f} m/s: "
             f"velocity descent at {node.cfg.landing_speed:g} m/s")
    return True


def descend(node: GuidanceNode, state: State) -> None:
    """The descent's setpoint for ``state``: held at the plans' end height over the pad, or (over
    it) down at the landing speed."""
    r, v = state.r_enu, state.v_enu
    t = node.scenario_time(latch=False)
    if t is not None:
        node.last_flight_state = (t, r.copy(), v.copy())
    held = None if node.descent_hold_ms is None else (state.time_boot_ms - node.descent_hold_ms) / 1e3
    if held is not None and held >= OVER_PAD_WINDOW and over_pad(*_recent(node, state, t), held):
        node.descent_hold_ms = None  # over the pad: down from here on
        node.event("descent_down", held_s=held)  # the touchdown's witness is looked for from here
        node.log(f"held {held:.1f} s, {np.hypot(*(r - node.pad)[:2]):.2f} m off the pad: down at the landing speed")
    if node.descent_hold_ms is not None:
        hold = np.array([node.pad[0], node.pad[1], node.guidance.rf[2]])
        node.send_target(TYPE_MASK_POSITION, state.time_boot_ms, position=enu_to_ned(hold))
        return
    down = np.array([0.0, 0.0, node.cfg.landing_speed])
    node.send_target(TYPE_MASK_DESCENT, state.time_boot_ms, position=enu_to_ned(node.pad), velocity=down)


def _recent(node: GuidanceNode, state: State, t: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The mean offset from the pad and velocity over the descent's last :data:`OVER_PAD_WINDOW`
    (``state`` alone without a scenario time)."""
    recent = [] if t is None else takewhile(lambda s: s[0] >= t - OVER_PAD_WINDOW, reversed(node.flown))
    states = [s for s in recent if not s[3]]  # newest first, no further back than the window
    if not states:
        return state.r_enu - node.pad, state.v_enu
    return (np.mean([s[1] for s in states], axis=0) - node.pad, np.mean([s[2] for s in states], axis=0))
