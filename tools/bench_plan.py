#!/usr/bin/env python3
"""Benchmark: Algorithm 1 (paper settings and our defaults) against the reference solver.

On the same random cases of each scenario (the ranges of `random_case`), in one
process, this prints the median solve time of each solver, the ratio to the
reference, the mean iterations and the mean true-dynamics errors (Eq. 33).
A last line per scenario gives the optimality gap of Algorithm 1 (our default)
against the multi-segment reference split at the gust switches, which meets
its tolerance in gusts too (``solve_reference_split``).
The machine is shared and noisy: each Algorithm 1 solve is repeated and its
median kept, and only medians and ratios are quoted.

    python tools/bench_plan.py [--cases 20] [--repeat 5] [--seed 1] [--wind-model airspeed]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from mavguide.defaults import WIND_MODEL
from mavguide.guidance.algorithm1 import PlanOptions, plan_landing, warm_up
from mavguide.model.gusts import SCENARIOS, generate_gusts
from mavguide.model.perturbation import WIND_MODELS
from mavguide.model.physics import Environment
from mavguide.reference.bvp import solve_reference, solve_reference_split
from mavguide.truth.evaluate import errors_at_end, evaluate_plan, simulate

RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])
SOLVERS = ("alg1-paper", "alg1-default", "reference")


def random_case(rng):
    r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000])
    v0 = rng.uniform([-100, -100, -500], [100, 100, -300])
    return r0, v0


def run_case(r0, v0, env, repeat):
    rows = {}
    for name, options in (("alg1-paper", PlanOptions.paper()), ("alg1-default", PlanOptions())):
        plans = [plan_landing(r0, v0, RF, VF, env, options) for _ in range(repeat)]
        ev = evaluate_plan(plans[-1], RF, VF, env)
        rows[name] = (statistics.median(p.compute_s for p in plans), plans[-1].iterations, ev.eps_r, ev.eps_v)
    ref = solve_reference(r0, v0, RF, VF, env)
    eps = (np.nan, np.nan)
    if ref.usable:
        ev = errors_at_end(simulate(ref.control, ref.T, r0, v0, env)[0], RF, VF)
        eps = (ev.eps_r, ev.eps_v)
    rows["reference"] = (ref.compute_s, ref.status, *eps)
    default = plan_landing(r0, v0, RF, VF, env, PlanOptions())
    split = solve_reference_split(r0, v0, RF, VF, env, T_expected=default.T)
    rows["gap"] = (default.cost / split.cost - 1.0 if split.success else np.nan, split.compute_s, split.status)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--wind-model", choices=tuple(WIND_MODELS), default=WIND_MODEL,
                        help="how the gusts enter the drag (default %(default)s)")
    args = parser.parse_args(argv)
    print(f"# wind model: {args.wind_model}", file=sys.stderr)
    warm_up()  # load (or compile) the kernels before anything is timed
    print(f"{'scenario':<9} {'solver':<13} {'median ms':>10} {'ref/this':>9} {'iters':>6} "
          f"{'mean eps_r m':>13} {'mean eps_v m/s':>15} {'ref status 0/1/other':>21}")
    for s_index, scenario in enumerate(args.scenarios.split(",")):
        start = time.perf_counter()
        results = {name: [] for name in (*SOLVERS, "gap")}
        for k in range(args.cases):
            rng = np.random.default_rng([args.seed, s_index, k])
            r0, v0 = random_case(rng)
            env = Environment(gusts=generate_gusts(scenario, rng=rng), wind_model=args.wind_model)
            for name, row in run_case(r0, v0, env, args.repeat).items():
                results[name].append(row)
            print(f"\r{scenario}: case {k + 1}/{args.cases}", end="", file=sys.stderr, flush=True)
        print("\r", end="", file=sys.stderr)
        ref_median = statistics.median(r[0] for r in results["reference"])
        statuses = [r[1] for r in results["reference"]]
        status_text = f"{statuses.count(0)}/{statuses.count(1)}/{len(statuses) - statuses.count(0) - statuses.count(1)}"
        for name in SOLVERS:
            rows = results[name]
            median = statistics.median(r[0] for r in rows)
            iters = f"{np.mean([r[1] for r in rows]):.1f}" if name != "reference" else "-"
            print(f"{scenario:<9} {name:<13} {median * 1e3:>10.2f} {ref_median / median:>9.1f} {iters:>6} "
                  f"{np.nanmean([r[2] for r in rows]):>13.3e} {np.nanmean([r[3] for r in rows]):>15.3e} "
                  f"{status_text if name == 'reference' else '':>21}")
        gaps = np.array([g[0] for g in results["gap"]])
        ok = np.isfinite(gaps)
        if ok.any():
            split_median = statistics.median(g[1] for g in results["gap"])
            print(f"{scenario:<9} optimality gap of alg1-default over the split reference: "
                  f"mean {np.mean(gaps[ok]) * 100:+.3f} %, "
                  f"min {np.min(gaps[ok]) * 100:+.3f} %, max {np.max(gaps[ok]) * 100:+.3f} % "
                  f"({ok.sum()}/{gaps.size} converged; split reference median {split_median:.2f} s)")
        else:
            print(f"{scenario:<9} split reference: no converged case")
        print(f"# {scenario}: {args.cases} cases in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
