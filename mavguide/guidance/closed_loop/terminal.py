"""Terminal descent: what the guidance flies once its plan has run out (pure numerics).

A plan ends at its final time ``T`` on the pad. Through a real link (delay, loss) the
vehicle can reach ``T`` a little above the pad or a little short of it; holding the
plan's last command then is open loop, and once flew a vehicle to 40 km. Past the
plan's end the guidance flies this law instead: a velocity loop whose reference
descends at a bounded rate and steers horizontally back over the target, with the
believed perturbation and the estimated disturbance cancelled::

    v_ref,h = sat(-k_r (r_h - r_f,h), v_h,max)
    v_ref,z = v_f,z - min(k_z (z - z_f), v_z,max)          (z above the target)
    a_c     = sat(k_v (v_ref - v), a_max) - f(t, r, v) - d

It can only descend (``v_ref,z <= v_f,z < 0`` above the target), so it never climbs
away. Vertically ``z'' + k_v z' + k_v k_z z = k_v v_f,z``: with ``k_v = 2``,
``k_z = 0.25`` /s its modes are -0.29 and -1.71 /s, and on the slow one
``v = lambda_1 (z - v_f,z / k_z)``, so the vehicle crosses the pad's height at
``-0.117`` m/s for a target of ``-0.1``: the law arrives at the target's vertical
speed without overshooting below it. The loop is slow against a link delay (0.2 s
costs 23 degrees of phase at the 2 rad/s crossover).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TerminalDescent"]


def _saturate(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector if norm <= limit else vector * (limit / norm)


@dataclass(frozen=True)
class TerminalDescent:
    """The bounded-rate descent law (gains in 1/s, limits in m/s and m/s^2)."""

    velocity_gain: float = 2.0
    position_gain: float = 0.25
    altitude_gain: float = 0.25
    max_horizontal_speed: float = 2.0
    max_descent_speed: float = 3.0
    max_correction: float = 5.0

    def __post_init__(self):
        for name in ("velocity_gain", "position_gain", "altitude_gain", "max_horizontal_speed",
                     "max_descent_speed", "max_correction"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"terminal descent: {name} must be positive")

    def reference_velocity(self, r: np.ndarray, rf: np.ndarray, vf: np.ndarray) -> np.ndarray:
        """The velocity the law steers to at position ``r``."""
        horizontal = _saturate(-self.position_gain * (r[:2] - rf[:2]), self.max_horizontal_speed)
        height = max(float(r[2] - rf[2]), 0.0)
        vertical = min(vf[2], 0.0) - min(self.altitude_gain * height, self.max_descent_speed)
        return np.array([horizontal[0], horizontal[1], vertical])

    def command(self, r, v, rf, vf, f_model, disturbance) -> np.ndarray:
        """The control ``a_c`` (ENU, m/s^2) at state ``(r, v)``, given the model's ``f`` there."""
        r, v = np.asarray(r, dtype=float), np.asarray(v, dtype=float)
        error = self.reference_velocity(r, np.asarray(rf, dtype=float), np.asarray(vf, dtype=float)) - v
        return _saturate(self.velocity_gain * error, self.max_correction) - f_model - disturbance
