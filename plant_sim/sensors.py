"""The vehicle's sensors: the state it reports is late, noisy and biased (pure numerics, no I/O).

Frame ``j`` of the scenario (``j = 0`` at its start) reports::

    r_j = r(t_j - delay) + b_r,j + sigma_r n_j        (n_j ~ N(0, 1) per axis)
    v_j = v(t_j - delay) + b_v,j + sigma_v n'_j
    b_j = b_j-1 + q sqrt(dt) m_j,  b_0 = 0             (the random-walk bias)

The delayed state is the true state of the frame ``delay / dt`` steps back when
that is a whole number (exactly that frame's numbers: a shift of the stream), else
linearly interpolated between the two frames around it. The frames before the
scenario's start are those of a vehicle that came to (r0, v0) at v0, ``r0 + v0 (t_j
- delay)`` for ``t_j < delay``: the first readings are late like every other, not
of a vehicle that stood still at r0 with its speed v0 (a filter that takes the
delay would see that as a jump of ``v0 delay``, 25 m at 500 m/s and 50 ms). Until
the scenario starts the vehicle waits at (r0, v0), and so does its reading: every
frame reports the draw of ``j = 0``. Each frame draws the same count of numbers from one generator
seeded once, so frame ``j``'s errors depend only on the seed and ``j``, never on
how long the client took to arm or how often a frame was re-sent.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from plant_sim.profile import VehicleProfile

__all__ = ["Sensors", "SENSOR_STREAM", "delay_steps"]

SENSOR_STREAM = 0x5E45  # spawn key of the sensors' random stream (apart from the gusts')
DRAWS_PER_FRAME = 12  # noise r, v and bias increments r, v: 3 each


def delay_steps(delay_ms: float, rate: float) -> float:
    """The delay in frames; snapped to the nearest whole number within 1e-9."""
    steps = delay_ms * rate / 1000.0
    return float(round(steps)) if abs(steps - round(steps)) < 1e-9 else steps


class Sensors:
    """Turns the true state of each frame into the reported one.

    Parameters
    ----------
    profile : VehicleProfile
    rate : float
        Frame rate (Hz).
    seed : int
    r0, v0 : array_like, shape (3,)
        The state held before the scenario starts.
    """

    def __init__(self, profile: VehicleProfile, rate: float, seed: int, r0, v0):
        self.profile = profile
        self.dt = 1.0 / rate
        self.delay = delay_steps(profile.sensor_delay_ms, rate)
        self.rng = np.random.default_rng([seed, SENSOR_STREAM])
        depth = int(math.floor(self.delay)) + 2
        r0, v0 = np.asarray(r0, dtype=float), np.asarray(v0, dtype=float)
        past = [np.concatenate([r0 - v0 * (k * self.dt), v0]) for k in range(depth - 1, -1, -1)]
        self.history: deque[np.ndarray] = deque(past, maxlen=depth)
        self.bias = np.zeros(6)
        self.frames = 0  # scenario frames measured (j of the last one)
        self.reading = self._read()

    def frame(self, r, v, started: bool) -> tuple[np.ndarray, np.ndarray]:
        """The reading of a new frame whose true state is ``(r, v)``."""
        if started:
            self.history.append(np.concatenate([r, v]))
            self.frames += 1
            self.reading = self._read()
        return self.reading[:3], self.reading[3:]

    def _read(self) -> np.ndarray:
        draws = self.rng.standard_normal(DRAWS_PER_FRAME)
        p = self.profile
        if self.frames > 0:  # b_0 = 0
            walk = np.repeat([p.bias_walk_r, p.bias_walk_v], 3) * math.sqrt(self.dt)
            self.bias = self.bias + walk * draws[6:]
        noise = np.repeat([p.sigma_r, p.sigma_v], 3) * draws[:6]
        return self.delayed() + self.bias + noise

    def delayed(self) -> np.ndarray:
        """The true state ``delay`` frames ago (interpolated between frames if fractional)."""
        whole = int(math.floor(self.delay))
        frac = self.delay - whole
        newer = self.history[-1 - whole]
        if frac == 0.0:
            return newer
        return (1.0 - frac) * newer + frac * self.history[-2 - whole]
