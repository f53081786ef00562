"""Landing error of a plan under the true dynamics (the paper's Eq. 33).

Integrate ``r' = v``, ``v' = f(t, r, v) + a_c(t)`` from 0 to ``T`` with a
tight-tolerance DOP853, restarted at every gust switch so that no step straddles
a discontinuity of ``f``, and compare the end state with the target.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from mavguide.model.physics import Environment


@dataclass(frozen=True)
class Evaluation:
    """End state of the true dynamics and its errors (Eq. 33).

    Attributes
    ----------
    r_T, v_T : ndarray, shape (3,)
    eps_r, eps_v : float
        ``|r(T) - r_f|`` and ``|v(T) - v_f|``.
    eps_r_xyz, eps_v_xyz : ndarray, shape (3,)
        Absolute per-component errors.
    """

    r_T: np.ndarray
    v_T: np.ndarray
    eps_r: float
    eps_v: float
    eps_r_xyz: np.ndarray
    eps_v_xyz: np.ndarray


def simulate(control: Callable, T: float, r0, v0, env: Environment, t0: float = 0.0,
             rtol: float = 1e-12, atol: float = 1e-9, t_eval=None):
    """Integrate the true dynamics under ``control(t)`` (plan time) over ``[0, T]``.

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
    breaks = np.concatenate([[0.0], env.gusts.switches_between(t0, t0 + T) - t0, [T]])
    y = np.concatenate([np.asarray(r0, float), np.asarray(v0, float)])
    samples = [] if t_eval is not None else None
    t_eval = None if t_eval is None else np.asarray(t_eval, dtype=float)
    for start, end in zip(breaks[:-1], breaks[1:]):
        # The gust is constant on (start, end): take its value at the midpoint so
        # the integrator never sees the switch.
        wind = env.gusts.at(t0 + 0.5 * (start + end))

        def rhs(t, state, wind=wind):
            f = env.vehicle_accel(state[:3], state[3:], wind)
            return np.concatenate([state[3:], f + control(t)])

        inside = None
        if t_eval is not None:
            inside = t_eval[(t_eval >= start) & ((t_eval < end) | ((end == T) & (t_eval <= end)))]
        sol = solve_ivp(rhs, (start, end), y, method="DOP853", rtol=rtol, atol=atol,
                        t_eval=inside if inside is not None and inside.size else None)
        if not sol.success:
            raise RuntimeError(f"true-dynamics integration failed: {sol.message}")
        if samples is not None and inside is not None and inside.size:
            samples.append(sol.y.T)
        y = sol.y[:, -1]
    if samples is not None:
        samples = np.concatenate(samples) if samples else np.empty((0, 6))
    return y, samples


def evaluate_control(T, a0, a1, r0, v0, rf, vf, env: Environment, t0: float = 0.0,
                     rtol: float = 1e-12) -> Evaluation:
    """Errors at ``T`` of the control ``a_c(t) = -(a0 + a1 t)`` flown in ``env``."""
    a0 = np.asarray(a0, dtype=float)
    a1 = np.asarray(a1, dtype=float)
    y_T, _ = simulate(lambda t: -(a0 + a1 * t), T, r0, v0, env, t0, rtol=rtol)
    return errors_at_end(y_T, rf, vf)


def evaluate_plan(plan, rf, vf, env: Environment, rtol: float = 1e-12) -> Evaluation:
    """:func:`evaluate_control` for a :class:`~mavguide.guidance.algorithm1.Plan`."""
    return evaluate_control(plan.T, plan.a0, plan.a1, plan.r0, plan.v0, rf, vf, env, plan.t0, rtol)


def errors_at_end(y_T, rf, vf) -> Evaluation:
    """Errors of an end state ``y_T = (r, v)`` against the target."""
    dr = y_T[:3] - np.asarray(rf, dtype=float)
    dv = y_T[3:] - np.asarray(vf, dtype=float)
    return Evaluation(
        r_T=y_T[:3].copy(), v_T=y_T[3:].copy(),
        eps_r=float(np.linalg.norm(dr)), eps_v=float(np.linalg.norm(dv)),
        eps_r_xyz=np.abs(dr), eps_v_xyz=np.abs(dv),
    )
