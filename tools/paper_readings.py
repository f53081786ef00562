#!/usr/bin/env python3
"""Readings of the paper's Section 5 text, each flown by Algorithm 1's paper variant.

Every reading changes one thing the paper's text leaves open (how the gusts are
drawn, how the landing error is integrated, N) and keeps the rest as the
experiment has it: the initial states of ``mavguide experiment``'s cases (seed 0,
the same draws), N = 50, M = 1000, trapezoid on uniform nodes, the airspeed wind
model. It prints one markdown table per scenario: the mean absolute error
components of each reading beside the paper's Algorithm 1 (Tables 2-4), and
the ratio ours / paper.

    python tools/paper_readings.py [--cases 200] [--readings all|name,name] [--scenarios none,uni,any]

Readings (names):

- ``ours``: the experiment's drawing: exponential gust durations (mean 5 s),
  one switching process for both components; ``uni`` w_x uniform in [0, 10],
  ``any`` w_x, w_y independent, uniform in [-10, 10]; errors from the true
  dynamics restarted at every gust switch;
- ``uniform-durations``, ``fixed-durations``: durations uniform in [0, 10] s
  or all 5 s (the first switch at a uniform phase in [0, 5] s);
- ``any-own-switches``: each component of ``any`` its own switching process
  ("both wind components generated independently as piecewise constant functions");
- ``any-magnitude-direction``: ``any`` as a speed uniform in [0, 10] and a
  direction uniform in [0, 2 pi) ("gusts with random magnitudes and directions");
- ``any-0-10``: ``any`` components uniform in [0, 10] ("the wind speed is
  uniformly distributed from 0 to 10 m/s" read for each component);
- ``ode45-default``, ``ode45-tight``: the landing error integrated across the
  gust jumps by an adaptive Runge-Kutta 4(5) (scipy's RK45, the pair of
  MATLAB's ode45) at ode45's default tolerances (rtol 1e-3, atol 1e-6) or at
  rtol 1e-10, atol 1e-10, without a restart at the switches;
- ``N=200``: 200 iterations instead of 50 (has N = 50 converged in gusts?);
- ``switch-nodes``: the trapezoid on M = 1000 nodes plus doubled nodes at the
  gust switches (how much the uniform nodes' smearing of the jumps costs);
- ``M=10000``: the trapezoid on 10000 uniform nodes.
"""
from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.integrate import solve_ivp

from mavguide.defaults import GUST_SCENARIOS
from mavguide.experiment.cases import R0_HIGH, R0_LOW, R_F, V0_HIGH, V0_LOW, V_F
from mavguide.guidance.planning.algorithm1 import PlanOptions, plan_landing, warm_up
from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import Environment
from mavguide.truth.evaluate import errors_at_end, evaluate_plan

HORIZON = 200.0
MEAN_DURATION = 5.0
MAX_SPEED = 10.0
PAPER_MEANS = {  # the paper's Algorithm 1, Tables 2-4 (mean absolute errors); None: unreadable in the OCR
    "none": (3.57e-4, 3.63e-4, 4.71e-4, None, 1.27e-3, 2.18e-3),
    "uni": (2.14e-1, 1.06e-3, 1.38e-3, 1.30e-2, 7.00e-3, 7.94e-3),
    "any": (3.08e-1, 3.11e-1, 3.13e-3, 1.87e-2, 1.80e-2, None),
}
LABELS = ("eps_x", "eps_y", "eps_z", "eps_vx", "eps_vy", "eps_vz")


def switch_times(rng, durations: str) -> np.ndarray:
    count = int(3 * HORIZON / MEAN_DURATION) + 10
    if durations == "exponential":
        steps = rng.exponential(MEAN_DURATION, size=count)
    elif durations == "uniform":
        steps = rng.uniform(0.0, 2 * MEAN_DURATION, size=count)
    else:
        steps = np.full(count, MEAN_DURATION)
        steps[0] = rng.uniform(0.0, MEAN_DURATION)
    times = np.cumsum(steps)
    return times[times < HORIZON]


def gusts(reading: str, scenario: str, rng) -> GustProfile:
    """The gusts of a case under a reading (the rng continues the case's own stream)."""
    if reading in ("ours", "ode45-default", "ode45-tight", "N=200", "switch-nodes", "M=10000"):
        return generate_gusts(scenario, rng=rng)
    durations = {"uniform-durations": "uniform", "fixed-durations": "fixed"}.get(reading, "exponential")
    if scenario == "uni":
        t = switch_times(rng, durations)
        return GustProfile(t, np.column_stack([rng.uniform(0, MAX_SPEED, t.size + 1), np.zeros(t.size + 1)]))
    if reading == "any-own-switches":
        tx, ty = switch_times(rng, durations), switch_times(rng, durations)
        wx, wy = rng.uniform(-MAX_SPEED, MAX_SPEED, tx.size + 1), rng.uniform(-MAX_SPEED, MAX_SPEED, ty.size + 1)
        t = np.union1d(tx, ty)
        mid = np.concatenate([[t[0] / 2], 0.5 * (t[:-1] + t[1:]), [t[-1] + 1]])
        return GustProfile(t, np.column_stack([wx[np.searchsorted(tx, mid)], wy[np.searchsorted(ty, mid)]]))
    t = switch_times(rng, durations)
    n = t.size + 1
    if reading == "any-magnitude-direction":
        speed, heading = rng.uniform(0, MAX_SPEED, n), rng.uniform(0, 2 * np.pi, n)
        return GustProfile(t, np.column_stack([speed * np.cos(heading), speed * np.sin(heading)]))
    low = 0.0 if reading == "any-0-10" else -MAX_SPEED
    return GustProfile(t, rng.uniform(low, MAX_SPEED, size=(n, 2)))


def ode45_errors(plan, env: Environment, rtol: float, atol: float):
    """The plan's control flown by RK45 over [0, T] in one piece, across the gust jumps."""
    def rhs(t, y):
        f = env.accel(np.array([t]), y[None, :3], y[None, 3:])[0]
        return np.concatenate([y[3:], f + plan.control(t)])

    res = solve_ivp(rhs, (0.0, plan.T), np.concatenate([plan.r0, plan.v0]), method="RK45", rtol=rtol, atol=atol)
    return errors_at_end(res.y[:, -1], R_F, V_F)


def options(reading: str) -> PlanOptions:
    if reading == "switch-nodes":
        return PlanOptions(N=50, M=1000, tol=None, integration="trapezoid", switch_nodes=True)
    return PlanOptions.paper(N=200 if reading == "N=200" else 50, M=10000 if reading == "M=10000" else 1000)


def errors(reading: str, scenario: str, k: int):
    rng = np.random.default_rng([0, GUST_SCENARIOS.index(scenario), k])
    r0, v0 = rng.uniform(R0_LOW, R0_HIGH), rng.uniform(V0_LOW, V0_HIGH)
    env = Environment(gusts=gusts(reading, scenario, rng))
    plan = plan_landing(r0, v0, R_F, V_F, env, options(reading))
    if not plan.success:
        return None
    if reading == "ode45-default":
        ev = ode45_errors(plan, env, 1e-3, 1e-6)
    elif reading == "ode45-tight":
        ev = ode45_errors(plan, env, 1e-10, 1e-10)
    else:
        ev = evaluate_plan(plan, R_F, V_F, env)
    return np.concatenate([ev.eps_r_xyz, ev.eps_v_xyz])


READINGS = ("ours", "uniform-durations", "fixed-durations", "any-own-switches", "any-magnitude-direction",
            "any-0-10", "ode45-default", "ode45-tight", "N=200", "switch-nodes", "M=10000")


def cell(ours: float, paper: float | None) -> str:
    ratio = f" ({ours / paper:.2g}x)" if paper else ""
    return f"{ours:.2e}{ratio}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--readings", default="all")
    p.add_argument("--scenarios", default="none,uni,any", help="the calm one flies the evaluator readings only")
    args = p.parse_args()
    names = READINGS if args.readings == "all" else tuple(args.readings.split(","))
    warm_up()
    for scenario in args.scenarios.split(","):
        print(f"\n**{scenario}** ({args.cases} cases; mean absolute error, ratio to the paper's Algorithm 1)\n")
        print("| reading | " + " | ".join(LABELS) + " | failed |")
        print("|---|" + "---|" * (len(LABELS) + 1))
        print("| paper | " + " | ".join("n/a" if v is None else f"{v:.2e}" for v in PAPER_MEANS[scenario]) + " | |")
        for name in names:
            if (scenario != "any" and name.startswith("any-")) or (scenario == "none" and "durations" in name):
                continue
            rows = [errors(name, scenario, k) for k in range(args.cases)]
            ok = np.array([r for r in rows if r is not None])
            means = ok.mean(axis=0) if ok.size else [math.nan] * len(LABELS)
            print(f"| {name} | " + " | ".join(cell(m, pv) for m, pv in zip(means, PAPER_MEANS[scenario], strict=True))
                  + f" | {len(rows) - len(ok)} |", flush=True)


if __name__ == "__main__":
    main()
