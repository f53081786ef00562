"""Whether any landing is left: the vehicle braked as hard as its engine can (pure numerics).

When no plan stays inside the thrust bounds (:mod:`~mavguide.guidance.closed_loop.bounded`),
the clipped command may still land: the bounded optimum has a saturated arc that no linear
control has. What decides is the hardest braking of the descent: the whole delivered thrust
``thrust_max`` straight up (no thrust of that size slows the descent more), flown through the
guidance's model (gravity and drag: drag brakes a falling vehicle, and leaving it out would
abort landings that are still possible). If that reaches the ground faster than the landing
bound allows, no control of this engine lands softly, and the node aborts (docs/derivations.md,
thrust shortfall). The abort then commands :func:`brake_command`, the thrust against the
velocity, which slows the sideways motion too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavguide.model.physics import Environment

__all__ = ["Braking", "hardest_braking", "brake_command"]

#: Heun steps over the time the vehicle would take to the ground at its present speed (the node checks
#: inside its 50 Hz loop: 80 evaluations of the model for that time), bounded to [MIN_STEP, MAX_STEP] s.
STEPS = 40
MIN_STEP, MAX_STEP = 0.02, 1.0
MAX_STEPS = 400  # braking still descending after these has its speed then as a bound on the ground's


@dataclass(frozen=True)
class Braking:
    """The hardest braking's outcome: the vertical speed at the ground (0: it stops above it),
    and the height above the ground where the vertical speed reaches 0 (``None``: it does not)."""

    ground_speed: float
    stop_height: float | None


def brake_command(v, thrust_max: float) -> np.ndarray:
    """The whole thrust against the velocity; straight up when the vehicle climbs or stands."""
    v = np.asarray(v, dtype=float)
    speed = float(np.linalg.norm(v))
    if v[2] >= 0.0 or speed == 0.0:
        return np.array([0.0, 0.0, thrust_max])
    return -thrust_max * v / speed


def hardest_braking(env: Environment, t: float, r, v, thrust_max: float, ground: float) -> Braking:
    """Fly the whole thrust ``thrust_max`` straight up from ``(r, v)`` at ``t`` until the vertical
    speed is 0 or the vehicle is at the height ``ground``."""
    r, v = np.asarray(r, dtype=float).copy(), np.asarray(v, dtype=float).copy()
    if r[2] <= ground:
        return Braking(abs(min(float(v[2]), 0.0)), None)
    elapsed = 0.0
    step = min(max((r[2] - ground) / (max(-v[2], 1e-3) * STEPS), MIN_STEP), MAX_STEP)
    for _ in range(MAX_STEPS):
        if v[2] >= 0.0:
            return Braking(0.0, float(r[2] - ground))
        acc0 = _accel(env, t + elapsed, r, v, thrust_max)
        r1, v1 = r + step * v, v + step * acc0
        acc1 = _accel(env, t + elapsed + step, r1, v1, thrust_max)
        r_next, v_next = r + 0.5 * step * (v + v1), v + 0.5 * step * (acc0 + acc1)
        if r_next[2] <= ground:
            share = (r[2] - ground) / (r[2] - r_next[2])  # the crossing, linearly inside the step
            return Braking(abs(min(float(v[2] + share * (v_next[2] - v[2])), 0.0)), None)
        r, v, elapsed = r_next, v_next, elapsed + step
    return Braking(abs(min(float(v[2]), 0.0)), None)


def _accel(env: Environment, t: float, r, v, thrust_max: float) -> np.ndarray:
    return env.accel(np.array([t]), r[None, :], v[None, :])[0] + np.array([0.0, 0.0, thrust_max])
