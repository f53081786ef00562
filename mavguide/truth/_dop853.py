"""The ``"dop853"`` method of :func:`mavguide.truth.integrate.integrate`.

scipy's DOP853 stepper at a tight tolerance, one run per gust-constant piece, the
touchdown located by the shared :func:`mavguide.truth.ground.locate_ground` on
the step's dense output. It flies every thrust law, functions of time included,
and is the independent reference of the compiled RK4 in the tests.
"""
from __future__ import annotations

from collections.abc import Callable
from itertools import pairwise

import numpy as np

from mavguide.model.perturbation import perturbation
from mavguide.truth import _rk4
from mavguide.truth.ground import locate_ground
from mavguide.truth.laws import COAST, VECTOR, ThrustLaw, clip_thrust

RTOL = 1e-11
ATOL = 1e-9  # m and m/s; positions are O(1e3..1e4), so rtol dominates until the ground


class _NonFinite(ArithmeticError):
    """The right-hand side is not finite (the state left the model's range)."""


def run(env, law: ThrustLaw, t0: float, r0: np.ndarray, v0: np.ndarray, t_end: float, limit: float,
        ground: bool, rtol: float = RTOL, atol: float = ATOL):
    """Integrate ``[t0, t_end]``: ``(status, t, r, v, clipped, message)`` (status codes of :mod:`._rk4`)."""
    from scipy.integrate import DOP853  # here: scipy stays off the path of the rk4 method (the plant's)

    cuts = [t0, *env.gusts.switches_between(t0, t_end).tolist(), t_end]
    y = np.concatenate([r0, v0])
    clipped = [False]
    for a, b in pairwise(cuts):
        # The gust is constant on (a, b): take it at the midpoint, never at a switch.
        wx, wy = env.gusts.at(np.asarray(0.5 * (a + b)))
        rhs = _rhs(law, float(wx), float(wy), env.params, limit, clipped)
        try:
            solver = DOP853(rhs, a, y, b, rtol=rtol, atol=atol)
            while solver.status == "running":
                t_old, y_old = solver.t, solver.y.copy()
                message = solver.step()
                if solver.status == "failed":
                    return _rk4.S_NON_FINITE, solver.t, *_split(solver.y), clipped[0], f"DOP853 failed: {message}"
                if ground and y_old[2] >= 0.0 >= solver.y[2]:
                    tau, y_hit = locate_ground(_from(solver.dense_output(), t_old), y_old, solver.y,
                                               solver.t - t_old, solver.t)
                    return _rk4.S_CROSSED, t_old + tau, *_split(y_hit), clipped[0], ""
        except _NonFinite:
            return _rk4.S_NON_FINITE, a, *_split(y), clipped[0], "non-finite right-hand side"
        y = solver.y
    return _rk4.S_END, t_end, *_split(y), clipped[0], ""


def _from(dense, t0: float) -> Callable[[float], np.ndarray]:
    """The dense output as a function of the offset from ``t0``."""
    return lambda s: dense(t0 + s)


def _split(y: np.ndarray):
    return y[:3].copy(), y[3:].copy()


def _rhs(law: ThrustLaw, wx: float, wy: float, phys: np.ndarray, limit: float, clipped: list):
    """``(v, f + u)`` of one gust-constant piece; records in ``clipped[0]`` whether the limit acted."""
    constant = law.kind in (VECTOR, COAST)
    if constant:
        u_const, hit = clip_thrust(law.unclipped(0.0, None), limit)
        clipped[0] = clipped[0] or hit

    def rhs(t, s):
        f = np.array(perturbation(s[2], s[3], s[4], s[5], wx, wy, phys))
        if not np.all(np.isfinite(f)):
            raise _NonFinite
        if constant:
            u = u_const
        else:
            u, hit = clip_thrust(law.unclipped(t, f), limit)
            clipped[0] = clipped[0] or hit
        return np.concatenate([s[3:], f + u])

    return rhs
