"""The plant's true dynamics: pure numerics, no I/O.

The vehicle is the paper's point mass in ENU (x east, y north, z up, landing pad at
the origin)::

    r' = v,    v' = f(t, r, v) + u

with ``f`` the full perturbation model of :mod:`mavguide.physics` (ISA drag, gusts,
inverse-square gravity) and ``u`` the thrust (specific force, m/s^2) of a
:class:`ThrustLaw` held over the step (zero-order hold).

Each step is integrated with DOP853 (8th order) at ``rtol = 1e-11``. With 20 ms steps
and dynamics whose time scales are seconds, the local truncation error of one DOP853
step is of order ``h^9 |y^(9)|``, far below the tolerance, so the error left is
round-off: the tests compare a whole flight against one uninterrupted integration at
``rtol = 1e-13`` and find differences in the micrometre range. The integration restarts
at every gust switch inside a step (the right-hand side is discontinuous there) and
touchdown (z = 0) is located by the integrator's event root finder on its 7th-order
dense output, not by interpolating between steps.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from mavguide.gusts import GustProfile
from mavguide.physics import FALCON9, Vehicle, perturbation

RTOL = 1e-11
ATOL = 1e-9  # m and m/s; positions are O(1e3..1e4), so rtol dominates until the ground

#: Thrust law kinds.
VECTOR = "vector"  # a constant thrust vector (the offboard setpoint, zero-order hold)
HOLD = "hold"  # thrust that cancels f, so the velocity is held (hold mode, failsafe)
COAST = "coast"  # no thrust (force-disarmed in flight)
KINDS = (VECTOR, HOLD, COAST)


@dataclass(frozen=True)
class ThrustLaw:
    """The thrust commanded over one step.

    Parameters
    ----------
    kind : str
        ``"vector"`` (constant ``vector``), ``"hold"`` (``u = -f(t, r, v)``: the
        velocity is held) or ``"coast"`` (``u = 0``).
    vector : ndarray, shape (3,)
        Thrust (specific force, ENU, m/s^2) for ``"vector"``.
    """

    kind: str = COAST
    vector: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown thrust law {self.kind!r}")
        object.__setattr__(self, "vector", np.asarray(self.vector, dtype=float).reshape(3))


@dataclass(frozen=True)
class StepResult:
    """End of one step: the state at ``t`` (touchdown instant if ``touchdown``)."""

    t: float
    r: np.ndarray
    v: np.ndarray
    touchdown: bool
    clipped: bool


def clip_thrust(u: np.ndarray, limit: float | None) -> tuple[np.ndarray, bool]:
    """Scale ``u`` down to the magnitude ``limit`` (None or 0: no limit)."""
    if not limit:
        return u, False
    norm = float(np.linalg.norm(u))
    if norm <= limit:
        return u, False
    return u * (limit / norm), True


@dataclass(frozen=True)
class Dynamics:
    """True dynamics of one scenario.

    Parameters
    ----------
    vehicle : Vehicle
    gusts : GustProfile
        On the scenario's time axis (t = 0 at the first step flown in offboard).
    thrust_limit : float, optional
        Maximum thrust magnitude (m/s^2); None or 0 means unlimited (the paper).
    """

    vehicle: Vehicle = FALCON9
    gusts: GustProfile = field(default_factory=GustProfile.calm)
    thrust_limit: float | None = None

    def wind(self, t: float) -> np.ndarray:
        """Gust ``(w_x, w_y)`` in force at scenario time ``t``."""
        return self.gusts.at(np.asarray(t, dtype=float))

    def thrust(self, law: ThrustLaw, t: float, r, v) -> tuple[np.ndarray, bool]:
        """Thrust (ENU) of ``law`` at one state, after the limit; and whether it clipped."""
        if law.kind == VECTOR:
            return clip_thrust(law.vector, self.thrust_limit)
        if law.kind == HOLD:
            f = perturbation(r, v, self.wind(t), self.vehicle)
            return clip_thrust(-f, self.thrust_limit)
        return np.zeros(3), False

    def step(self, t: float, r, v, dt: float, law: ThrustLaw) -> StepResult:
        """Integrate ``[t, t + dt]`` under ``law``; stop early at touchdown.

        The interval is split at the gust switches inside it so that the integrator
        never steps across a discontinuity of ``f``.
        """
        y = np.concatenate([np.asarray(r, dtype=float), np.asarray(v, dtype=float)])
        t_end = t + dt
        cuts = [t, *self.gusts.switches_between(t, t_end).tolist(), t_end]
        clipped = False
        for a, b in zip(cuts[:-1], cuts[1:]):
            wind = self.wind(0.5 * (a + b))
            y, t_hit, piece_clipped = self._piece(a, b, y, wind, law)
            clipped = clipped or piece_clipped
            if t_hit is not None:
                r_td = y[:3].copy()
                r_td[2] = 0.0  # the event is z = 0; drop the root finder's ~1e-12 m residue
                return StepResult(t_hit, r_td, y[3:].copy(), True, clipped)
        return StepResult(t_end, y[:3].copy(), y[3:].copy(), False, clipped)

    def _piece(self, a: float, b: float, y: np.ndarray, wind: np.ndarray, law: ThrustLaw):
        """One gust-constant piece ``[a, b]``: new state, touchdown time or None, clipped."""
        vehicle, limit = self.vehicle, self.thrust_limit
        u_const, clipped = clip_thrust(law.vector, limit) if law.kind == VECTOR else (None, False)
        clip_seen = [clipped]

        def rhs(_t, s):
            f = perturbation(s[:3], s[3:], wind, vehicle)
            if law.kind == VECTOR:
                acc = f + u_const
            elif law.kind == HOLD:
                u, hit = clip_thrust(-f, limit)
                clip_seen[0] = clip_seen[0] or hit
                acc = f + u
            else:
                acc = f
            return np.concatenate([s[3:], acc])

        def ground(_t, s):
            return s[2]

        ground.terminal = True
        ground.direction = -1.0
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=RTOL, atol=ATOL, events=ground)
        if sol.status == -1 or not np.all(np.isfinite(sol.y[:, -1])):
            raise FloatingPointError(f"integration failed on [{a:.3f}, {b:.3f}] s: {sol.message}")
        if sol.t_events[0].size:
            return sol.y_events[0][0], float(sol.t_events[0][0]), clip_seen[0]
        return sol.y[:, -1], None, clip_seen[0]


def touchdown_errors(r, v, r_f, v_f) -> tuple[float, float]:
    """``eps_r = |r - r_f|`` and ``eps_v = |v - v_f|`` (Eq. 33)."""
    eps_r = float(np.linalg.norm(np.asarray(r, dtype=float) - np.asarray(r_f, dtype=float)))
    eps_v = float(np.linalg.norm(np.asarray(v, dtype=float) - np.asarray(v_f, dtype=float)))
    return eps_r, eps_v
