"""The split reference: the landing TPBVP by collocation with a mesh node on every gust switch.

Collocation cannot meet its tolerance across a jump of ``f`` inside a mesh
interval. Here the flight is cut at the gust switches into ``K`` pieces, each
with its gust constant, and piece ``j`` is mapped onto ``x`` in ``[j, j + 1]``
by ``t = start_j + d_j s(x - j)`` (``d_j`` its duration; the last piece ends at
the unknown ``T``). One ``solve_bvp`` system of the 12 states and costates runs
over ``x`` in ``[0, K]``: states and costates are continuous across a switch
(``f`` jumps in time only), so the pieces join by the continuity of the
collocation itself, and every integer ``x`` (a switch) stays a mesh node.
``s' = dt/dx`` ramps down to zero at both ends of every piece
(:func:`time_map`): time stops at a switch, so the right-hand side in ``x``,
``d_j s' (dy/dt)``, is continuous there although ``f`` jumps. The
reparametrization is exact: the solution is that of the problem in ``t``.

The solve is warm-started from Algorithm 1's plan (our default variant): its
trajectory, its costates ``lambda_v = a0 + a1 t``, ``lambda_r = -a1`` and its
``T``, which lies within a fraction of a percent of the optimum.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import simpson, solve_bvp

from mavguide.guidance.planning.algorithm1 import Plan, PlanOptions, plan_landing
from mavguide.model.physics import Environment, perturbation_jacobians

#: Initial mesh nodes of every piece between its ramps, chosen by measurement (tools/bench_reference.py,
#: docs/experiment.md): fewer refine to coarser meshes that land less accurately.
INITIAL_NODES = 40


#: Width, in ``x``, of the ramps at both ends of a piece where its time slows to a stop.
RAMP = 0.05
_RATE = 1.0 / (1.0 - RAMP)  # the rate between the ramps: a piece's x-length covers its duration


def time_map(tau):
    """Fraction of a piece's duration at ``tau = x - j`` in ``[0, 1]``: ``s(tau)`` with ``s(0) = 0``, ``s(1) = 1``.

    ``s'`` rises linearly from 0 over the first :data:`RAMP`, is constant, and falls linearly to 0
    over the last: the right-hand side in ``x`` vanishes at both ends of every piece.
    """
    tau = np.asarray(tau, dtype=float)
    return np.where(tau < RAMP, _RATE * tau * tau / (2 * RAMP),
                    np.where(tau > 1.0 - RAMP, 1.0 - _RATE * (1.0 - tau) ** 2 / (2 * RAMP),
                             _RATE * (tau - RAMP / 2)))


def time_rate(tau):
    """``s'(tau)``."""
    return _RATE * np.minimum(1.0, np.minimum(tau, 1.0 - tau) / RAMP)


def inverse_time_map(s):
    """``tau`` with ``time_map(tau) = s``, for ``s`` in ``[0, 1]``."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    edge = _RATE * RAMP / 2
    return np.where(s < edge, np.sqrt(2 * RAMP * s / _RATE),
                    np.where(s > 1.0 - edge, 1.0 - np.sqrt(2 * RAMP * (1.0 - s) / _RATE), s / _RATE + RAMP / 2))


def piece_mesh(n: int) -> np.ndarray:
    """Initial nodes of a piece in ``[0, 1]``: ``n`` between the ramps, and two inside each ramp."""
    return np.concatenate([np.linspace(0.0, RAMP, 3)[:-1], np.linspace(RAMP, 1.0 - RAMP, max(n, 2)),
                           np.linspace(1.0 - RAMP, 1.0, 3)[1:]])


def solve_split(r0, v0, rf, vf, env: Environment, t0: float, switches: np.ndarray, guess_plan: Plan | None,
                paper_guess, T_guess: float, tol: float, max_nodes: int, initial_nodes: int = INITIAL_NODES):
    """One collocation solve with the switches ``switches`` (plan time) inside the flight.

    ``guess_plan`` is Algorithm 1's plan (or None: then ``paper_guess(t) -> (12, n)``
    is the guess). Returns ``(solve_bvp result, starts, durations function)``.
    """
    starts = np.concatenate([[0.0], switches])
    K = starts.size
    T0 = max(T_guess, starts[-1] + 1.0)
    mids = 0.5 * (starts + np.append(switches, T0))
    winds = env.gusts.at(t0 + mids)  # constant on each piece (interior point: no ambiguity)

    def durations(T):
        return np.append(np.diff(starts), T - starts[-1])

    x = np.concatenate([j + piece_mesh(initial_nodes)[(j > 0):] for j in range(K)])
    guess = (lambda t: plan_guess(guess_plan, t)) if guess_plan is not None else paper_guess
    y_guess = guess(plan_time(x, starts, durations(T0)))

    def rhs(x, y, p):
        j = np.clip(np.floor(x).astype(int), 0, K - 1)
        rate = durations(p[0])[j] * time_rate(x - j)
        return rate * _free_dynamics(y, winds[j], env)

    def bc(ya, yb, p):
        f_end = env.vehicle_accel(yb[0:3], yb[3:6], winds[-1])
        hamiltonian = -0.5 * yb[9:12] @ yb[9:12] + yb[6:9] @ yb[3:6] + yb[9:12] @ f_end
        return np.concatenate([ya[0:3] - r0, ya[3:6] - v0, yb[0:3] - rf, yb[3:6] - vf, [hamiltonian]])

    with np.errstate(all="ignore"):
        sol = solve_bvp(rhs, bc, x, y_guess, p=[T0], tol=tol, max_nodes=max_nodes)
    return sol, starts, durations


def plan_time(x: np.ndarray, starts: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Plan time of mesh points ``x`` (piece ``j`` on ``[j, j + 1]``)."""
    j = np.clip(np.floor(x).astype(int), 0, starts.size - 1)
    return starts[j] + time_map(x - j) * durations[j]


def warm_plan(r0, v0, rf, vf, env: Environment, t0: float) -> Plan | None:
    """Algorithm 1's plan (our default variant) to start from, or None if it fails."""
    plan = plan_landing(r0, v0, rf, vf, env, PlanOptions(), t0=t0)
    return plan if plan.success and np.isfinite(plan.T) and plan.T > 0 else None


def plan_guess(plan: Plan, t: np.ndarray) -> np.ndarray:
    """``(r, v, lambda_r, lambda_v)`` of Algorithm 1's plan at plan times ``t``: shape (12, n)."""
    r, v = plan.predicted_state(t)
    lam_v = plan.a0 + plan.a1 * t[:, None]
    return np.hstack([r, v, np.tile(-plan.a1, (t.size, 1)), lam_v]).T


def _free_dynamics(y, wind, env: Environment):
    """``d(r, v, l_r, l_v)/dt`` with the gust ``wind`` (n, 2) of each column."""
    r, v, lam_r, lam_v = y[0:3].T, y[3:6].T, y[6:9].T, y[9:12].T
    f = env.vehicle_accel(r, v, wind)
    dfdr, dfdv = perturbation_jacobians(r, v, wind, env.vehicle, env.wind_model)
    dlam_r = -np.einsum("kij,ki->kj", dfdr, lam_v)
    dlam_v = -(lam_r + np.einsum("kij,ki->kj", dfdv, lam_v))
    return np.vstack([v.T, (f - lam_v).T, dlam_r.T, dlam_v.T])


def piece_costate(sol, starts: np.ndarray, durations: np.ndarray):
    """``lambda_v`` at plan times ``t`` (n,) -> (n, 3), from the piece each time falls in."""
    def lam_v(t):
        t = np.asarray(t, dtype=float)
        j = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, starts.size - 1)
        return sol(j + inverse_time_map((t - starts[j]) / durations[j]))[9:12].T
    return lam_v


def piece_cost(sol, durations: np.ndarray, samples: int = 401) -> float:
    """``1/2 int |lambda_v|^2 dt``, Simpson's rule in ``x`` on every piece (``dt = d s'(x - j) dx``)."""
    tau = np.linspace(0.0, 1.0, samples)
    total = 0.0
    for j, d in enumerate(durations):
        lam = sol(j + tau)[9:12]
        total += 0.5 * d * simpson(np.sum(lam * lam, axis=0) * time_rate(tau), x=tau)
    return float(total)
