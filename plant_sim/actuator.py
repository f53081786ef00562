"""The vehicle's engine: bounds, transport delay, first-order lag, scale and misalignment.

Pure numerics, no I/O. The command latched at step ``k`` (the thrust of the
offboard setpoint, ENU, m/s^2) goes through, in order:

1. **bounds** (:func:`bound_command`): tilted back to ``tilt_max`` from vertical
   (magnitude kept), then its magnitude clipped into ``[thrust_min, thrust_max]``;
2. **transport delay** ``T_d``: it reaches the actuator at ``t_k + T_d`` (inside a
   step when ``T_d`` is not a whole number of steps);
3. **lag**: the actuator output ``a`` follows the command ``c`` in force,
   ``tau a' = c - a``, exactly: ``a(t) = c + (a(t0) - c) exp(-(t - t0) / tau)``;
4. **scale and misalignment**: the true thrust is ``u = s R a``, ``R`` the tilt
   by ``misalignment_deg`` towards ``misalignment_az_deg``.

The bounds act on the command: the lag's output is an average of bounded
commands, so it stays inside the maximum and the pointing cone (both convex);
the scale error then makes the true thrust differ from the command, as a real
engine's does. The actuator starts at the scenario start in steady state on its
first command: before a command reaches it, it holds the first one.

For the integrator each step becomes pieces of at most one time constant, on
each of which the exponential is flown as the thrust linear in time with the
same mean and first moment: the thrust's whole effect on ``v`` and ``r`` at the
end of each piece is then exact (only the drag's dependence on the path inside
it sees the difference), and the line stays between the command and the
piece's starting output.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mavguide.model.thrust import bound_command
from mavguide.truth.laws import VECTOR, ThrustLaw
from plant_sim.profile import VehicleProfile
from plant_sim.sensors import delay_steps

__all__ = ["Actuator", "Latched", "bound_command", "lag_moments", "misalignment_matrix"]

def misalignment_matrix(angle_deg: float, azimuth_deg: float) -> np.ndarray:
    """Rotation tilting a vector by ``angle_deg`` towards the azimuth (ENU; from north, to east).

    About the horizontal axis ``k = up x d``, ``d = (sin az, cos az, 0)``: the
    vertical goes to ``up cos(angle) + d sin(angle)`` (Rodrigues' formula).
    """
    az, angle = math.radians(azimuth_deg), math.radians(angle_deg)
    k = np.array([-math.cos(az), math.sin(az), 0.0])
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * (cross @ cross)


def lag_moments(h: float, tau: float) -> tuple[float, float, float]:
    """The line ``p + q s`` with the mean and first moment of ``exp(-s / tau)`` on ``[0, h]``,
    and ``exp(-h / tau)``: ``(p, q, decay)``.

    With ``I0 = int e``, ``I1 = int s e``: ``p = 4 I0 / h - 6 I1 / h^2``,
    ``q = 12 I1 / h^3 - 6 I0 / h^2`` (the normal equations of the two moments).
    """
    x = h / tau
    decay = math.exp(-x)
    i0 = -tau * math.expm1(-x)
    i1 = tau * tau * (-math.expm1(-x) - x * decay)
    return 4.0 * i0 / h - 6.0 * i1 / h**2, 12.0 * i1 / h**3 - 6.0 * i0 / h**2, decay


@dataclass(frozen=True)
class Latched:
    """One latched command: its bounded thrust, the setpoint stamp, whether the bounds acted."""

    thrust: np.ndarray
    ms: int | None
    clipped: bool


class Actuator:
    """The engine between the offboard setpoints and the true dynamics (one per vehicle).

    Parameters
    ----------
    profile : VehicleProfile
    rate : float
        Step rate (Hz).
    """

    def __init__(self, profile: VehicleProfile, rate: float):
        self.profile = profile
        self.dt = 1.0 / rate
        self.tau = profile.thrust_lag_ms / 1000.0
        delay = delay_steps(profile.thrust_delay_ms, rate)
        self.whole, self.frac = int(math.floor(delay)), delay - math.floor(delay)
        self.gain = profile.thrust_scale * misalignment_matrix(profile.misalignment_deg, profile.misalignment_az_deg)
        self.depth = self.whole + 2
        self.line: deque[Latched] = deque(maxlen=self.depth)
        self.output = np.zeros(3)  # the lag's state (bounded-command units), set by the first command
        self.energy = 0.0  # 1/2 int |u|^2 dt of the true thrust flown

    def reset(self) -> None:
        """Forget every command (the next one starts the actuator in steady state again)."""
        self.line.clear()

    def latch(self, thrust, ms: int | None) -> Latched:
        """Bound the command of the step about to fly and put it on the delay line."""
        p = self.profile
        bounded, clipped = bound_command(thrust, p.thrust_min, p.thrust_max, p.tilt_max_deg)
        entry = Latched(bounded, ms, clipped)
        if not self.line:
            self.line.extend([entry] * self.depth)  # steady state on the first command
            self.output = bounded
        else:
            self.line.append(entry)
        return entry

    def in_force(self) -> list[tuple[float, Latched]]:
        """``(start within the step, command)`` of each command in force over the step latched last."""
        newest = self.line[-1 - self.whole]
        if self.frac == 0.0:
            return [(0.0, newest)]
        return [(0.0, self.line[-2 - self.whole]), (self.frac * self.dt, newest)]

    def pieces(self, t0: float) -> list[tuple[float, float, ThrustLaw]]:
        """The step from scenario time ``t0`` as ``(start, duration, law)``; advances the lag."""
        commands = self.in_force()
        out = []
        for i, (start, entry) in enumerate(commands):
            end = commands[i + 1][0] if i + 1 < len(commands) else self.dt
            out += self._fly(t0 + start, end - start, entry.thrust)
        return out

    def _fly(self, t: float, h: float, command: np.ndarray) -> list[tuple[float, float, ThrustLaw]]:
        self.energy += self._energy(h, command)
        if not self.tau:
            self.output = command
            return [(t, h, ThrustLaw(VECTOR, self.gain @ command))]
        n = max(1, math.ceil(h / self.tau - 1e-12))
        out, piece = [], h / n
        for i in range(n):
            p, q, decay = lag_moments(piece, self.tau)
            gap = self.output - command
            start = t + i * piece
            out.append((start, piece, ThrustLaw.linear(self.gain @ (command + p * gap), self.gain @ (q * gap), start)))
            self.output = command + decay * gap
        return out

    def _energy(self, h: float, command: np.ndarray) -> float:
        """``1/2 int |u|^2`` of the true thrust over ``h`` from the lag's present output (exact:
        ``u = G (c + g e^{-s/tau})``, ``g`` the gap to the command)."""
        c = self.gain @ command
        if not self.tau:
            return 0.5 * float(c @ c) * h
        g = self.gain @ (self.output - command)
        tau = self.tau
        return 0.5 * (float(c @ c) * h - 2.0 * float(c @ g) * tau * math.expm1(-h / tau)
                      - float(g @ g) * 0.5 * tau * math.expm1(-2.0 * h / tau))

    def true_thrust(self) -> np.ndarray:
        """The thrust flown now (ENU, m/s^2): ``s R a``."""
        return self.gain @ self.output
