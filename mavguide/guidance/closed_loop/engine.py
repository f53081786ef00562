"""What the guidance knows of its engine: thrust bounds, transport delay and lag (pure numerics).

A real engine does not deliver the command it is sent: the command is clipped to
the engine's bounds, reaches it ``delay`` later, and the thrust follows it with a
first-order lag ``tau a' = c - a``. The guidance knows these nominal figures (not
the engine's scale error or misalignment, which it cannot know) and uses this
model twice:

- the state estimator's input is the thrust the engine delivered, not the one
  commanded (:meth:`EngineModel.mean`), so a lag or a clip is not taken for a
  disturbance;
- the command is compensated (:func:`lead_command`) so that the thrust the lag
  delivers over the next lag time has the mean the plan asks for.

Between commands the lag's output is exactly ``a(t) = c + (a_i - c) exp(-(t - t_i) / tau)``.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mavguide.model.thrust import bound_command

__all__ = ["EngineSettings", "EngineModel", "lag_mean_weight", "lead_command"]

KEPT = 512  # commands remembered (seconds of history at the setpoint rate)
Vector = tuple[float, float, float]


@dataclass(frozen=True)
class EngineSettings:
    """The engine's nominal figures as the guidance knows them (0: ideal / no bound).

    Parameters
    ----------
    lag : float
        First-order lag time constant (s).
    delay : float
        Transport delay of a command to the engine (s).
    thrust_min, thrust_max : float
        Bounds of the specific thrust (m/s^2); ``thrust_max`` 0 for none.
    tilt_max_deg : float
        Pointing limit from vertical (deg); 0 for none.
    """

    lag: float = 0.0
    delay: float = 0.0
    thrust_min: float = 0.0
    thrust_max: float = 0.0
    tilt_max_deg: float = 0.0

    def __post_init__(self):
        for name in ("lag", "delay", "thrust_min", "thrust_max", "tilt_max_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"engine: {name} must be a finite number >= 0 (got {value})")
        if self.thrust_max and self.thrust_min > self.thrust_max:
            raise ValueError(f"engine: thrust_min {self.thrust_min:g} is above thrust_max {self.thrust_max:g}")

    @property
    def bounded(self) -> bool:
        return bool(self.thrust_min or self.thrust_max or self.tilt_max_deg)

    def bound(self, c) -> tuple[np.ndarray, bool]:
        """The command inside the bounds, and whether it had to change."""
        return bound_command(c, self.thrust_min, self.thrust_max, self.tilt_max_deg)


def lag_mean_weight(h: float, tau: float) -> float:
    """``g`` with mean output ``c + (a0 - c) g`` over a step ``h`` held at ``c`` from ``a0``:
    ``g = tau / h (1 - exp(-h / tau))`` (1 for no step, 0 for no lag)."""
    if tau <= 0.0:
        return 0.0
    if h <= 0.0:
        return 1.0
    return -tau / h * math.expm1(-h / tau)


class EngineModel:
    """The engine's input history and the lag's output, as functions of scenario time.

    Each command enters at the time it reaches the engine (sent + link lag + delay)
    and holds until the next one; before the first, the first is held in steady state.
    The history is kept in plain floats: :meth:`mean` runs several times a step, and on three
    numbers each a numpy operation costs more than the arithmetic (the same operations in the
    same order as on arrays, so the same numbers to the last bit).
    """

    def __init__(self, settings: EngineSettings):
        self.settings = settings
        # (start, command in force from start, lag output at start)
        self.history: deque[tuple[float, Vector, Vector]] = deque(maxlen=KEPT)
        self.clipped = 0  # commands the bounds changed

    def enter(self, start: float, command) -> np.ndarray:
        """The (bounded) command reaching the engine at ``start``; returns it."""
        c, clipped = self.settings.bound(np.asarray(command, dtype=float))
        self.clipped += int(clipped)
        held = tuple(c.tolist())
        if not self.history:
            self.history.append((start, held, held))
            return c
        start = max(start, self.history[-1][0])  # commands reach the engine in order
        a = self._output(start)
        if start == self.history[-1][0]:
            self.history.pop()
        self.history.append((start, held, a))
        return c

    def _segment(self, t: float) -> int:
        for i in range(len(self.history) - 1, -1, -1):
            if self.history[i][0] <= t:
                return i
        return 0

    def output(self, t: float) -> np.ndarray:
        """The lag's output (the thrust delivered, nominally) at time ``t``."""
        return np.array(self._output(t)) if self.history else np.zeros(3)

    def _output(self, t: float) -> Vector:
        start, c, a = self.history[self._segment(t)]
        tau = self.settings.lag
        if tau <= 0.0:
            return c
        if t <= start:
            return a
        e = math.exp(-(t - start) / tau)
        return (c[0] + (a[0] - c[0]) * e, c[1] + (a[1] - c[1]) * e, c[2] + (a[2] - c[2]) * e)

    def mean(self, t0: float, t1: float) -> np.ndarray:
        """Mean thrust delivered over ``[t0, t1]`` (the output at ``t0`` if ``t1 <= t0``)."""
        if not self.history:
            return np.zeros(3)
        if t1 <= t0:
            return self.output(t0)
        x = y = z = 0.0
        i = self._segment(t0)
        t = t0
        while t < t1:
            end = self.history[i + 1][0] if i + 1 < len(self.history) else math.inf
            piece_end = min(end, t1)
            if piece_end > t:
                dx, dy, dz = self._integral(i, t, piece_end)
                x, y, z = x + dx, y + dy, z + dz
            t = piece_end
            i += 1
        h = t1 - t0
        return np.array((x / h, y / h, z / h))

    def _integral(self, i: int, u0: float, u1: float) -> Vector:
        start, c, a = self.history[i]
        tau = self.settings.lag
        d = u1 - u0
        if tau <= 0.0:
            return c[0] * d, c[1] * d, c[2] * d
        # int_{u0}^{u1} (c + (a - c) e^{-(s - start)/tau}) ds, from the segment's start (also before it)
        e0 = math.exp(-max(u0 - start, 0.0) / tau)
        e1 = math.exp(-max(u1 - start, 0.0) / tau)
        de = e0 - e1
        return (c[0] * d + (a[0] - c[0]) * tau * de, c[1] * d + (a[1] - c[1]) * tau * de,
                c[2] * d + (a[2] - c[2]) * tau * de)


def lead_command(u_mean, a_start, tau: float, h: float) -> np.ndarray:
    """The command that makes the lag's mean output over the next ``H = max(tau, h)`` equal
    ``u_mean`` (the control's mean over that horizon), from the output ``a_start``:
    ``c = (u_mean - g a_start) / (1 - g)``, ``g`` = :func:`lag_mean_weight` ``(H, tau)``.

    The horizon is the lag's own time: inverting it over one step instead would multiply
    every error by about ``2 tau / h`` (10 for a 100 ms lag at 50 Hz); over ``tau`` the
    factor is ``1 / (1 - g) = e``, and a jump of the control (a replan, the switch to
    the terminal descent) is settled in about ``tau`` instead of ringing on.
    """
    u_mean, a_start = np.asarray(u_mean, dtype=float), np.asarray(a_start, dtype=float)
    if tau <= 0.0:
        return u_mean
    g = lag_mean_weight(max(tau, h), tau)
    return (u_mean - g * a_start) / (1.0 - g)
