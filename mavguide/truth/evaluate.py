"""Landing error of a plan under the true dynamics (the paper's Eq. 33).

Fly the plan's control ``a_c(t) = -(a0 + a1 t)`` (a thrust law linear in time)
from 0 to ``T`` through the one true-dynamics integrator
(:func:`mavguide.truth.integrate.integrate`, compiled RK4 by default, cut at the
gust switches, no stop at the ground) and compare the end state with the target.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mavguide.model.physics import Environment
from mavguide.truth.errors import Evaluation, errors_at_end
from mavguide.truth.integrate import integrate
from mavguide.truth.laws import ThrustLaw

__all__ = ["Evaluation", "errors_at_end", "simulate", "evaluate_control", "evaluate_plan"]


def simulate(control: Callable, T: float, r0, v0, env: Environment, t0: float = 0.0,
             rtol: float = 1e-12, atol: float = 1e-9, t_eval=None):
    """Integrate the true dynamics under ``control(t)`` (plan time) over ``[0, T]`` (DOP853).

    Parameters
    ----------
    control : callable
        ``control(t) -> ndarray (3,)``, the commanded acceleration ``a_c`` (ENU).
    T : float
    r0, v0 : array_like, shape (3,)
    env : Environment
        Scenario time of plan time ``t`` is ``t0 + t``.
    rtol, atol : float
        DOP853 tolerances.
    t_eval : array_like, optional
        Plan times at which to return the state as well.

    Returns
    -------
    y_T : ndarray, shape (6,)
        ``(r, v)`` at ``T``.
    samples : ndarray, shape (len(t_eval), 6) or None
    """
    times = None if t_eval is None else t0 + np.asarray(t_eval, dtype=float)
    res = integrate(env, ThrustLaw.of(control, t0), (t0, t0 + T), r0, v0, method="dop853", ground=False,
                    t_eval=times, rtol=rtol, atol=atol)
    if not res.success:
        raise RuntimeError(f"true-dynamics integration failed: {res.message}")
    return np.concatenate([res.r, res.v]), res.samples


def evaluate_control(T, a0, a1, r0, v0, rf, vf, env: Environment, t0: float = 0.0,
                     method: str = "rk4", **options) -> Evaluation:
    """Errors at ``T`` of the control ``a_c(t) = -(a0 + a1 t)`` flown in ``env``.

    ``method`` and ``options`` are those of :func:`~mavguide.truth.integrate.integrate`.
    """
    law = ThrustLaw.linear(-np.asarray(a0, dtype=float), -np.asarray(a1, dtype=float), t0)
    res = integrate(env, law, (t0, t0 + T), r0, v0, method=method, ground=False, **options)
    if not res.success:
        raise RuntimeError(f"true-dynamics integration failed: {res.message}")
    return errors_at_end(np.concatenate([res.r, res.v]), rf, vf)


def evaluate_plan(plan, rf, vf, env: Environment, method: str = "rk4", **options) -> Evaluation:
    """:func:`evaluate_control` for a :class:`~mavguide.guidance.planning.algorithm1.Plan`."""
    return evaluate_control(plan.T, plan.a0, plan.a1, plan.r0, plan.v0, rf, vf, env, plan.t0, method, **options)
