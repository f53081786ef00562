"""A standard multicopter's last metres, as PX4 flies them: held at the plans' end height over the
pad on a position setpoint until it is over the pad (:func:`~mavguide.node.px4_rules.over_pad`,
judged on the mean of the last :data:`OVER_PAD_WINDOW` of states: PX4's estimate wanders), then down at the
landing speed on a velocity setpoint, its horizontal position held over the pad by the vehicle.
The hold is on the height, not on a vertical speed of 0: PX4's vertical speed estimate is biased
by a decimetre per second near the ground, and a vehicle held at 0 on it sank to the ground in 20 s.

The last :data:`CRAWL_HEIGHT` go down at :data:`CRAWL_SPEED`, as PX4's own landing does (its
MPC_LAND_ALT3 and MPC_LAND_CRWL): PX4's vertical speed estimate errs by 0.1-0.3 m/s near the
ground, so a vehicle commanded at the landing speed met it up to 0.25 m/s faster, or crawled at
half the speed asked. The height is a downward distance sensor's when the vehicle sends one (PX4's
height estimate lags a descent by up to a metre), else the estimate's above the pad; with that
sensor the speed asked is also corrected by :func:`speed_error`, the difference between the
descent's speed by the sensor and by the estimate, so that the vehicle goes down at the speed
meant, not at the speed PX4 believes.

Horizontally the same: PX4's horizontal velocity estimate near the ground was biased by 0.2-0.5 m/s
against the rate its own position estimate moved at (and the truth with it), and PX4's velocity loop
tracks its setpoint on that estimate, so a vehicle held on the pad's position stood 0.25 m off it
(its P-only position loop) or drifted a metre away from it in the descent. :func:`velocity_bias` is
that difference over the last :data:`OVER_PAD_WINDOW` (the mean velocity estimate less the fitted
rate of the position estimate), sent as the setpoint's velocity feed-forward, so that PX4's loop
holds the position it believes; "over the pad" is judged on that rate, not on the biased velocity."""
from __future__ import annotations

import math
from itertools import takewhile
from typing import TYPE_CHECKING

import numpy as np

from mavguide.model.frames import enu_to_ned
from mavguide.node.px4_rules import TYPE_MASK_DESCENT, TYPE_MASK_HOLD, over_pad
from mavguide.node.view import State

if TYPE_CHECKING:
    from mavguide.node.node import GuidanceNode

__all__ = ["at_terminal_height", "descend", "final_speed", "speed_error", "velocity_bias", "CRAWL_HEIGHT",
           "CRAWL_SPEED"]

OVER_PAD_WINDOW = 1.0  # s of vehicle time
CRAWL_HEIGHT = 1.0  # m above the ground (PX4's MPC_LAND_ALT3)
CRAWL_SPEED = 0.3  # m/s down (PX4's MPC_LAND_CRWL)
RANGE_FRESH_MS = 500  # ms of vehicle time a distance sensor's reading stands for the height
RANGE_WINDOW_MS = 600  # ms of vehicle time of readings the speed's error is fitted on
MAX_SPEED_ERROR = 0.3  # m/s: a larger difference is an estimate's jump, corrected by this much only
MIN_DESCENT_SPEED = 0.1  # m/s down: the least speed asked however large the error
MAX_VELOCITY_BIAS = 0.5  # m/s: the horizontal feed-forward at most (PX4's MPC_XY_P: 0.5 m of offset)


def final_speed(landing_speed: float) -> float:
    """The speed (m/s down) a descent at ``landing_speed`` meets the ground at: the crawl's."""
    return min(CRAWL_SPEED, landing_speed)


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
    offset, drift, bias = _recent(node, state, t)
    if held is not None and held >= OVER_PAD_WINDOW and over_pad(offset, drift, held):
        node.descent_hold_ms = None  # over the pad: down from here on
        # the touchdown's witness is looked for from here
        node.event("descent_down", held_s=held, velocity_bias_enu=[float(bias[0]), float(bias[1])])
        node.log(f"held {held:.1f} s, {np.hypot(*(r - node.pad)[:2]):.2f} m off the pad, velocity estimate biased by "
                 f"({bias[0]:+.2f}, {bias[1]:+.2f}) m/s east, north: down at the landing speed")
    feed = enu_to_ned(bias)
    if node.descent_hold_ms is not None:
        hold = np.array([node.pad[0], node.pad[1], node.guidance.rf[2]])
        node.send_target(TYPE_MASK_HOLD, state.time_boot_ms, position=enu_to_ned(hold), velocity=feed)
        return
    down = np.array([feed[0], feed[1], _speed(node, state)])
    node.send_target(TYPE_MASK_DESCENT, state.time_boot_ms, position=enu_to_ned(node.pad), velocity=down)


def velocity_bias(times, positions, velocities) -> np.ndarray:
    """How much faster (ENU m/s, horizontal; vertical 0) the velocity estimate says the vehicle moves
    than its position estimate does over the states ``times`` (s), ``positions`` and ``velocities``:
    the mean velocity less the slope of a line fitted to each axis of the positions, within
    :data:`MAX_VELOCITY_BIAS`; 0 over less than half of :data:`OVER_PAD_WINDOW`."""
    if len(times) < 2 or max(times) - min(times) < 0.5 * OVER_PAD_WINDOW:
        return np.zeros(3)
    return _bias(np.mean(velocities, axis=0), _drift(list(times), positions))


def _drift(times: list[float], positions) -> np.ndarray:
    """The horizontal rate (ENU m/s, vertical 0) of ``positions`` at ``times``: a line fitted to each axis."""
    return np.array([_slope(times, [float(p[axis]) for p in positions]) for axis in range(2)] + [0.0])


def _bias(mean_velocity, drift) -> np.ndarray:
    """The horizontal ``mean_velocity`` less ``drift``, within :data:`MAX_VELOCITY_BIAS`."""
    bias = np.array([mean_velocity[0] - drift[0], mean_velocity[1] - drift[1], 0.0])
    norm = float(np.hypot(bias[0], bias[1]))
    return bias * min(1.0, MAX_VELOCITY_BIAS / norm) if norm > 0.0 else bias


def speed_error(readings, now_ms: int) -> float:
    """How much faster (m/s down) the vehicle goes down by its distance sensor than by its height
    estimate: the two heights of ``readings`` ((time_boot_ms, range, estimate) as
    :class:`~mavguide.node.view.VehicleView` keeps them) fitted by a line each over the last
    :data:`RANGE_WINDOW_MS`, within ``±MAX_SPEED_ERROR``; 0 without four readings over half that
    window, the newest not older than :data:`RANGE_FRESH_MS` at ``now_ms``."""
    if not readings or now_ms - readings[-1][0] > RANGE_FRESH_MS:
        return 0.0
    newest = readings[-1][0]
    recent = [r for r in readings if r[0] >= newest - RANGE_WINDOW_MS and math.isfinite(r[2])]
    if len(recent) < 4 or recent[-1][0] - recent[0][0] < RANGE_WINDOW_MS // 2:
        return 0.0
    t = [1e-3 * (r[0] - newest) for r in recent]
    error = _slope(t, [r[2] for r in recent]) - _slope(t, [r[1] for r in recent])
    return max(-MAX_SPEED_ERROR, min(MAX_SPEED_ERROR, error))


def _slope(x: list[float], y: list[float]) -> float:
    """The least-squares line's slope of ``y`` on ``x``."""
    mx, my = sum(x) / len(x), sum(y) / len(y)
    return sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sum((a - mx) ** 2 for a in x)


def _speed(node: GuidanceNode, state: State) -> float:
    """The speed asked: the landing speed, or the crawl's from :data:`CRAWL_HEIGHT` down (and on,
    once begun), less the :func:`speed_error` the distance sensor shows."""
    crawl = final_speed(node.cfg.landing_speed)
    if node.crawl_since_ms is None:
        height, source = _height(node, state)
        if height < CRAWL_HEIGHT:
            node.crawl_since_ms = state.time_boot_ms
            node.event("descent_crawl", height=height, source=source)
            node.log(f"{height:.2f} m above the ground ({source}): down at {crawl:g} m/s")
    target = node.cfg.landing_speed if node.crawl_since_ms is None else crawl
    return max(MIN_DESCENT_SPEED, target - speed_error(node.view.ground_ranges, state.time_boot_ms))


def _height(node: GuidanceNode, state: State) -> tuple[float, str]:
    """The height above the ground and where it comes from: a fresh distance sensor's reading, else
    the estimate above the pad."""
    readings = node.view.ground_ranges
    if readings and abs(state.time_boot_ms - readings[-1][0]) <= RANGE_FRESH_MS:
        return readings[-1][1], "distance sensor"
    return float(state.r_enu[2] - node.pad[2]), "estimate"


def _recent(node: GuidanceNode, state: State, t: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over the descent's last :data:`OVER_PAD_WINDOW`: the mean offset from the pad, the rate the
    position moves at sideways (a line fitted to each axis) and the :func:`velocity_bias`;
    ``state``'s offset and velocity and no bias without a scenario time or over less than half the window."""
    recent = [] if t is None else takewhile(lambda s: s[0] >= t - OVER_PAD_WINDOW, reversed(node.flown))
    states = [s for s in recent if not s[3]]  # newest first, no further back than the window
    if len(states) < 2 or states[0][0] - states[-1][0] < 0.5 * OVER_PAD_WINDOW:
        return state.r_enu - node.pad, state.v_enu, np.zeros(3)
    times, positions = [s[0] for s in states], [s[1] for s in states]
    drift = _drift(times, positions)
    return np.mean(positions, axis=0) - node.pad, drift, _bias(np.mean([s[2] for s in states], axis=0), drift)
