"""The plant's true dynamics, one zero-order-hold step at a time: pure numerics, no I/O.

The vehicle is the paper's point mass in ENU (x east, y north, z up, landing pad at
the origin)::

    r' = v,    v' = f(t, r, v) + u

with ``f`` the full perturbation model (ISA drag, gusts, inverse-square gravity)
and ``u`` the thrust (specific force, m/s^2) of a :class:`ThrustLaw` held over the
step. :meth:`Dynamics.step` is the one true-dynamics integrator
(:func:`mavguide.truth.integrate.integrate`: compiled RK4 by default, DOP853 as
the reference) over one step, stopping at touchdown.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mavguide.defaults import WIND_MODEL
from mavguide.model.gusts import GustProfile
from mavguide.model.physics import Environment
from mavguide.model.vehicle import FALCON9, Vehicle
from mavguide.truth.errors import errors_at_end
from mavguide.truth.integrate import METHODS as _METHODS
from mavguide.truth.integrate import SUBSTEP, TruthResult, integrate
from mavguide.truth.laws import COAST, HOLD, KINDS, LINEAR, VECTOR, ThrustLaw, clip_thrust

__all__ = [
    "Dynamics", "StepResult", "ThrustLaw", "VECTOR", "HOLD", "COAST", "LINEAR", "KINDS", "METHODS",
    "RK4", "DOP853", "SUBSTEP", "clip_thrust", "touchdown_errors",
]

RK4 = "rk4"
DOP853 = "dop853"
METHODS = tuple(_METHODS)

#: The result of :meth:`Dynamics.step` (``t``, ``r``, ``v``, ``touchdown``, ``clipped``, ...).
StepResult = TruthResult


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
        Integrator: compiled fixed-substep RK4 (default) or DOP853 (the reference).
    wind_model : {"push", "airspeed"}
        How the gusts enter the drag (:class:`~mavguide.model.physics.Environment`).
    """

    vehicle: Vehicle = FALCON9
    gusts: GustProfile = field(default_factory=GustProfile.calm)
    thrust_limit: float | None = None
    method: str = RK4
    wind_model: str = WIND_MODEL
    env: Environment = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown integration method {self.method!r}")
        if self.thrust_limit is not None and self.thrust_limit < 0.0:
            raise ValueError("thrust limit must be >= 0 (0 or None: unlimited)")
        object.__setattr__(self, "env", Environment(self.vehicle, self.gusts, self.wind_model))

    def wind(self, t: float) -> np.ndarray:
        """Gust ``(w_x, w_y)`` in force at scenario time ``t``."""
        return self.gusts.at(np.asarray(t, dtype=float))

    def thrust(self, law: ThrustLaw, t: float, r, v) -> tuple[np.ndarray, bool]:
        """Thrust (ENU) of ``law`` at one state, after the limit; and whether it clipped."""
        f = self.env.vehicle_accel(r, v, self.wind(t)) if law.kind == HOLD else None
        return clip_thrust(law.unclipped(t, f), self.thrust_limit)

    def step(self, t: float, r, v, dt: float, law: ThrustLaw) -> StepResult:
        """Integrate ``[t, t + dt]`` under ``law``; stop early at touchdown.

        Raises
        ------
        FloatingPointError
            If the state turns non-finite (e.g. above the ISA model's range).
        """
        res = integrate(self.env, law, (t, t + dt), r, v, self.thrust_limit, self.method)
        if not res.success:
            raise FloatingPointError(f"integration failed on [{t:.3f}, {t + dt:.3f}] s: {res.message}")
        return res


def touchdown_errors(r, v, r_f, v_f) -> tuple[float, float]:
    """``eps_r = |r - r_f|`` and ``eps_v = |v - v_f|`` (Eq. 33)."""
    ev = errors_at_end(np.concatenate([np.asarray(r, dtype=float), np.asarray(v, dtype=float)]), r_f, v_f)
    return ev.eps_r, ev.eps_v
