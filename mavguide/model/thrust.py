"""Thrust bounds: the one clipping rule of the engine's specific thrust (plain numbers, no I/O).

The plant's engine clips what it is commanded with it, and the guidance's engine model
predicts the same clip, so the estimator never takes a clipped command for a disturbance.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["bound_command"]

UP = np.array([0.0, 0.0, 1.0])


def bound_command(u, thrust_min: float = 0.0, thrust_max: float = 0.0,
                  tilt_max_deg: float = 0.0) -> tuple[np.ndarray, bool]:
    """``u`` inside the bounds (0 = no bound), and whether it had to change.

    Outside the pointing cone the command keeps its magnitude and azimuth and is
    tilted back onto the cone (a command pointing straight down goes straight
    up); a zero command under a minimum thrust points up.
    """
    u = np.asarray(u, dtype=float)
    out = u.copy()
    norm = float(np.linalg.norm(out))
    if tilt_max_deg and norm > 0.0 and math.degrees(math.acos(max(-1.0, min(1.0, out[2] / norm)))) > tilt_max_deg:
        horizontal = math.hypot(out[0], out[1])
        tilt = math.radians(tilt_max_deg)
        side = out[:2] / horizontal if horizontal > 0.0 else np.zeros(2)
        out = norm * np.array([math.sin(tilt) * side[0], math.sin(tilt) * side[1], math.cos(tilt)])
        if horizontal == 0.0:
            out = norm * UP
    if thrust_max and norm > thrust_max:
        out = out * (thrust_max / norm)
    elif norm < thrust_min:
        out = out * (thrust_min / norm) if norm > 0.0 else thrust_min * UP
    return out, not np.array_equal(out, u)
