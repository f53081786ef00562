"""Plans inside the engine's thrust bounds: Algorithm 1's free final time, chosen among the feasible.

Pure numerics, no I/O. Algorithm 1 picks the energy-optimal final time ``T*``. When
that plan's control leaves the bounds (``thrust_max``, ``thrust_min``, the pointing
limit), the same landing flown in another time ``T`` may stay inside them: for a
fixed ``T`` the linear problem has one solution (:func:`~mavguide.guidance.planning.linear.coefficients`),
made consistent with the nonlinear perturbation by iterating the forcing along it
(Algorithm 1's loop with ``T`` held). The bounded plan is the feasible fixed-``T``
plan of least energy: a grid of ``T / T*`` on both sides, then bisection between the
best feasible time and ``T*``. (``T*`` meets the linear problem's free-time condition
with the forcing frozen, so a fixed time next to it can cost slightly less, ~0.1 %.)

The control is linear in time, so its largest size is at one end: a shorter flight
brakes less at the start and more at the end, a longer one the other way round
(on the paper's initial states the start's peak is the larger one, and ``0.9 T*``
to ``0.95 T*`` balances them). The family therefore rescues plans that exceed the
bound by a few percent; beyond that the bounded optimum has a saturated arc, which
no linear control has. Plans that dip below the pad on the way (a slow landing can)
or whose iteration has not settled are not candidates.

When no time on the grid is feasible the landing cannot be flown inside the
bounds; :func:`bounded_plan` then returns the plan that exceeds them least, marked
``feasible=False``, so the caller can report it and fly the clipped command.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from mavguide.guidance.closed_loop.engine import EngineSettings
from mavguide.guidance.planning.algorithm1 import STATUS_CONVERGED, Plan
from mavguide.guidance.planning.linear import Forcing, coefficients, cost, linear_trajectory
from mavguide.model.physics import Environment

__all__ = ["BoundedPlan", "bounded_plan", "violation", "fixed_time_plan"]

#: Final times tried, as multiples of the optimal one (nearest first on each side).
T_FACTORS = (0.98, 1.02, 0.95, 1.05, 0.9, 1.1, 0.85, 1.2, 0.8, 1.35, 1.5)
BISECTIONS = 5
NODES = 200  # nodes of a fixed-time plan's forcing
ITERATIONS = 12
TOL = 1e-9
CONVERGED = 1e-6  # relative change of the last iteration for a plan to count
GROUND_SLACK = 1e-6  # m below the target's height a plan may touch
CHECKS = 64  # points of [0, T] where the bounds are checked (the control is linear in t)


@dataclass(frozen=True)
class BoundedPlan:
    """A plan and whether it stays inside the bounds (``excess``: by how much it leaves them, m/s^2)."""

    plan: Plan
    feasible: bool
    excess: float
    searched: int  # fixed-time plans tried


def violation(plan: Plan, engine: EngineSettings) -> float:
    """How far the plan's control leaves the bounds (m/s^2 of thrust; 0 inside them)."""
    t = np.linspace(0.0, plan.T, CHECKS)
    u = plan.control(t)
    norm = np.linalg.norm(u, axis=1)
    excess = 0.0
    if engine.thrust_max:
        excess = max(excess, float(np.max(norm - engine.thrust_max)))
    if engine.thrust_min:
        excess = max(excess, float(np.max(engine.thrust_min - norm)))
    if engine.tilt_max_deg:
        cos_limit = math.cos(math.radians(engine.tilt_max_deg))
        vertical_needed = cos_limit * norm  # the thrust's vertical part inside the cone
        excess = max(excess, float(np.max(vertical_needed - u[:, 2])))
    return max(excess, 0.0)


def fixed_time_plan(T: float, start: Plan, rf, vf, env: Environment) -> Plan:
    """The landing from ``start``'s initial state in exactly ``T``: Algorithm 1's iteration of
    the forcing along the trajectory, with ``T`` held (the first forcing is ``start``'s,
    stretched to ``[0, T]``)."""
    began = time.perf_counter()
    r0, v0, t0 = start.r0, start.v0, start.t0
    rf, vf = np.asarray(rf, dtype=float), np.asarray(vf, dtype=float)
    nodes = np.linspace(0.0, T, NODES)
    forcing = Forcing.from_samples(nodes, start.forcing.at(nodes * (start.T / T))[0])
    a0 = a1 = np.zeros(3)
    changes = []
    for i in range(ITERATIONS):
        _, F_T, Phi_T, _ = forcing.at_time(T)
        new0, new1 = coefficients(T, r0, v0, rf, vf, F_T, Phi_T)
        scale = max(float(np.linalg.norm(new0)), 1e-12)
        change = float(max(np.linalg.norm(new0 - a0), np.linalg.norm(new1 - a1) * T)) / scale
        a0, a1 = new0, new1
        changes.append(change)
        if i and change < TOL:
            break
        r, v = linear_trajectory(nodes, r0, v0, a0, a1, forcing)
        forcing = Forcing.from_samples(nodes, env.accel(t0 + nodes, r, v))
    ok = bool(np.all(np.isfinite(a0)) and np.all(np.isfinite(a1))) and changes[-1] < CONVERGED
    if ok:  # a slower landing can dip below the pad and climb back: the linear problem has no ground
        r, _ = linear_trajectory(nodes, r0, v0, a0, a1, forcing)
        ok = bool(np.min(r[:, 2]) >= rf[2] - GROUND_SLACK)
    return replace(start, T=float(T), a0=a0, a1=a1, iterations=len(changes), T_history=np.full(len(changes), T),
                   change_history=np.asarray(changes), cost=cost(T, a0, a1) if ok else float("nan"),
                   compute_s=time.perf_counter() - began, status=STATUS_CONVERGED if ok else 2,
                   message=f"fixed final time T = {T:.6g} s inside the thrust bounds", forcing=forcing)


def bounded_plan(optimal: Plan, rf, vf, env: Environment, engine: EngineSettings,
                 keep_T: float | None = None, search: bool = True) -> BoundedPlan:
    """The optimal plan if it is inside the bounds, else the feasible final time of least
    energy (or, if there is none, the plan that leaves the bounds least).

    ``keep_T``: the time to go of the bounded plan flown so far; if it is still feasible it is
    kept, so that replans do not hop between final times (each hop is a new plan to fly).
    ``search=False`` tries only the optimal plan and ``keep_T`` (one fixed-time plan instead
    of a dozen: a replan must not stall a vehicle whose setpoints it feeds).
    """
    excess = violation(optimal, engine)
    if not optimal.success or excess == 0.0 or not engine.bounded:
        return BoundedPlan(optimal, excess == 0.0, excess, 0)
    began = time.perf_counter()
    least: tuple[float, Plan, float] = (1.0, optimal, excess)
    if keep_T is not None and keep_T > 0.0:
        kept = fixed_time_plan(keep_T, optimal, rf, vf, env)
        if kept.success:
            kept_excess = violation(kept, engine)
            if kept_excess == 0.0:
                return BoundedPlan(_timed(kept, optimal, began), True, 0.0, 1)
            if kept_excess < excess:
                least = (keep_T / optimal.T, kept, kept_excess)
    if not search:
        plan = least[1] if least[1] is optimal else _timed(least[1], optimal, began)
        return BoundedPlan(plan, False, least[2], int(keep_T is not None))
    tried: list[tuple[float, Plan, float]] = []  # (factor, plan, excess)
    for factor in T_FACTORS:
        plan = fixed_time_plan(optimal.T * factor, optimal, rf, vf, env)
        if plan.success:
            tried.append((factor, plan, violation(plan, engine)))
    feasible = [item for item in tried if item[2] == 0.0]
    if not feasible:
        least = min([least, *tried], key=lambda item: item[2])
        plan = least[1] if least[1] is optimal else _timed(least[1], optimal, began)
        return BoundedPlan(plan, False, least[2], len(tried))
    factor, best, _ = min(feasible, key=lambda item: item[1].cost)
    inside, outside = factor, 1.0  # bisect towards T*, where the energy is lower
    for _ in range(BISECTIONS):
        middle = 0.5 * (inside + outside)
        plan = fixed_time_plan(optimal.T * middle, optimal, rf, vf, env)
        if plan.success and violation(plan, engine) == 0.0:
            inside, best = middle, plan
        else:
            outside = middle
    return BoundedPlan(_timed(best, optimal, began), True, 0.0, len(tried) + BISECTIONS)


def _timed(plan: Plan, optimal: Plan, began: float) -> Plan:
    """The plan with the whole solve's time: the optimal plan's and the search's."""
    return replace(plan, compute_s=optimal.compute_s + (time.perf_counter() - began))
