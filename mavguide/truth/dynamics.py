"""The plant's true dynamics: pure numerics, no I/O.

The vehicle is the paper's point mass in ENU (x east, y north, z up, landing pad at
the origin)::

    r' = v,    v' = f(t, r, v) + u

with ``f`` the full perturbation model of :mod:`mavguide.model.physics` (ISA drag, gusts,
inverse-square gravity) and ``u`` the thrust (specific force, m/s^2) of a
:class:`ThrustLaw` held over the step (zero-order hold).

Integration (``method="rk4"``, the default): classical RK4 with fixed substeps of at
most :data:`SUBSTEP` (5 ms, four per 20 ms step), compiled with numba
(:mod:`mavguide.truth._rk4`). Inside a step the right-hand side is smooth (constant
thrust, constant gust between the switches where the step is cut), and its time
scales are long: the Jacobian of ``f`` has norm ~0.05 /s (drag ``2 k rho |v| A``,
density scale height ~ 1e4 m at 400 m/s), so ``h lambda ~ 3e-4`` and the local
error ``(h lambda)^5 / 120`` is below double-precision round-off. What is left is
round-off, as with the former adaptive DOP853 at ``rtol = 1e-11``: the tests find a
whole 45 s flight with gusts within ~2e-11 m and m/s of a DOP853 integration at
``rtol = 1e-13``, and its touchdown within ~1e-11 s.
The integration restarts at every gust switch inside a step (the right-hand side
is discontinuous there). Touchdown (a downward crossing of z = 0 at the end of a
substep) is located inside that substep by a safeguarded Newton iteration on the
length of a re-integrated RK4 step, to a few ulp of t, not by interpolating
between steps.

``method="dop853"`` keeps the former integrator (``solve_ivp`` DOP853 at
``rtol = 1e-11`` with its event root finder, ~0.3 ms a step, twice that with a gust
switch inside): the independent reference of the tests and the baseline of
``tools/bench_plant_step.py``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from mavguide.model.gusts import GustProfile
from mavguide.model.physics import FALCON9, Vehicle, perturbation
from mavguide.truth import _rk4 as _fast

#: Longest RK4 substep (s). Round-off, not truncation, limits the accuracy from
#: 20 ms down (see the module docstring); 5 ms leaves a 4^4 = 256-fold margin on the
#: truncation error for slower step rates or faster dynamics, at ~1 us a step.
SUBSTEP = 5e-3

#: Integration methods of :class:`Dynamics`.
RK4 = "rk4"  # compiled fixed-step RK4 (default)
DOP853 = "dop853"  # solve_ivp DOP853 (the former integrator; reference and benchmark)
METHODS = (RK4, DOP853)

RTOL = 1e-11  # of the DOP853 method
ATOL = 1e-9  # m and m/s; positions are O(1e3..1e4), so rtol dominates until the ground

#: Thrust law kinds.
VECTOR = "vector"  # a constant thrust vector (the offboard setpoint, zero-order hold)
HOLD = "hold"  # thrust that cancels f, so the velocity is held (hold mode, failsafe)
COAST = "coast"  # no thrust (force-disarmed in flight)
KINDS = (VECTOR, HOLD, COAST)
_KIND_CODES = {VECTOR: _fast.K_VECTOR, HOLD: _fast.K_HOLD, COAST: _fast.K_COAST}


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
    method : {"rk4", "dop853"}
        Integrator: compiled fixed-step RK4 (default) or the former ``solve_ivp``
        DOP853 path (kept as an independent reference and for the benchmark).
    """

    vehicle: Vehicle = FALCON9
    gusts: GustProfile = field(default_factory=GustProfile.calm)
    thrust_limit: float | None = None
    method: str = RK4
    # The kernel's physics constants, built once per instance (not per step).
    _phys: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown integration method {self.method!r}")
        if self.thrust_limit is not None and self.thrust_limit < 0.0:
            raise ValueError("thrust limit must be >= 0 (0 or None: unlimited)")
        object.__setattr__(self, "_phys", _fast.physics_params(self.vehicle))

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

        Raises
        ------
        FloatingPointError
            If the state turns non-finite (e.g. above the ISA model's range).
        """
        if self.method == DOP853:
            return self._step_dop853(t, r, v, dt, law)
        t_out, r1, v1, touchdown, clipped, finite = _fast.step(
            float(t), np.asarray(r, dtype=float), np.asarray(v, dtype=float), float(dt),
            _KIND_CODES[law.kind], law.vector, float(self.thrust_limit or 0.0), SUBSTEP,
            self.gusts.t, self.gusts.w, self._phys)
        if not finite:
            raise FloatingPointError(f"integration failed on [{t:.3f}, {t + dt:.3f}] s: non-finite state")
        if touchdown:
            r1[2] = 0.0  # the event is z = 0; drop the root finder's ~1e-12 m residue
        return StepResult(t_out, r1, v1, touchdown, clipped)

    def _step_dop853(self, t: float, r, v, dt: float, law: ThrustLaw) -> StepResult:
        """:meth:`step` with ``solve_ivp`` DOP853 and its event root finder."""
        y = np.concatenate([np.asarray(r, dtype=float), np.asarray(v, dtype=float)])
        t_end = t + dt
        cuts = [t, *self.gusts.switches_between(t, t_end).tolist(), t_end]
        clipped = False
        for a, b in zip(cuts[:-1], cuts[1:]):
            wind = self.wind(0.5 * (a + b))
            y, t_hit, piece_clipped = self._piece_dop853(a, b, y, wind, law)
            clipped = clipped or piece_clipped
            if t_hit is not None:
                r_td = y[:3].copy()
                r_td[2] = 0.0  # the event is z = 0; drop the root finder's ~1e-12 m residue
                return StepResult(t_hit, r_td, y[3:].copy(), True, clipped)
        return StepResult(t_end, y[:3].copy(), y[3:].copy(), False, clipped)

    def _piece_dop853(self, a: float, b: float, y: np.ndarray, wind: np.ndarray, law: ThrustLaw):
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
