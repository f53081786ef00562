"""A standard multicopter's last metres, as PX4 flies them: from the plans' end height down at the
landing speed on a velocity setpoint, its horizontal position held over the pad by the vehicle,
the height held until it is over the pad (:func:`~mavguide.node.px4_rules.over_pad`)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mavguide.model.frames import enu_to_ned
from mavguide.node.px4_rules import TYPE_MASK_DESCENT, over_pad
from mavguide.node.view import State

if TYPE_CHECKING:
    from mavguide.node.node import GuidanceNode

__all__ = ["at_terminal_height", "descend"]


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
    """The descent's setpoint for ``state``: down at the landing speed over the pad, or (still off
    it) the height held."""
    r, v = state.r_enu, state.v_enu
    t = node.scenario_time(latch=False)
    if t is not None:
        node.last_flight_state = (t, r.copy(), v.copy())
    held = None if node.descent_hold_ms is None else (state.time_boot_ms - node.descent_hold_ms) / 1e3
    if held is not None and over_pad(r - node.pad, v, held):
        node.descent_hold_ms = None  # over the pad: down from here on
        node.event("descent_down", held_s=held)  # the touchdown's witness is looked for from here
        node.log(f"held {held:.1f} s, {np.hypot(*(r - node.pad)[:2]):.2f} m off the pad: down at the landing speed")
    down = np.array([0.0, 0.0, 0.0 if node.descent_hold_ms is not None else node.cfg.landing_speed])
    node.send_target(TYPE_MASK_DESCENT, state.time_boot_ms, position=enu_to_ned(node.pad), velocity=down)
