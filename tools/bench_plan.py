#!/usr/bin/env python3
"""Benchmark: Algorithm 1 (paper variant, cubic, spectral) against the reference solver.

On the same random cases of each scenario (the ranges of `random_case`), in one
process, this prints per scenario and wind model:

- the median solve time of each solver, the ratio to the reference, the mean
  iterations, nodes and true-dynamics errors (Eq. 33), and the speed-up of the
  spectral method over the cubic one;
- a line per scenario with the optimality gap of Algorithm 1 (our default)
  against the multi-segment reference split at the gust switches;
- where the time goes (`time` lines): per method, the median time inside the
  compiled kernels, per iteration and per node and iteration, and the share of
  the plan spent outside the kernels (Python: arguments, result objects);
- warm-started replans as the guidance node makes them (`replan` lines): the
  closed loop of `mavguide.guidance.closed_loop.law.fly` at 10 replans a second, its
  plans' median compute time per method and the factor between them;
- batched planning (`batch` line, once): K cases by `plan_landings` in one call
  against K separate `plan_landing` calls, per case.

The machine is shared and noisy: each Algorithm 1 solve is repeated and its
median kept, and only medians and ratios are quoted.

    python tools/bench_plan.py [--cases 20] [--repeat 5] [--seed 1] [--wind-model airspeed|push|all]
                               [--replan-cases 2] [--batch 1000] [--no-reference]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from mavguide.defaults import GUST_SCENARIOS, WIND_MODEL
from mavguide.guidance.closed_loop.law import ClosedLoopGuidance, GuidanceSettings, fly
from mavguide.guidance.planning import _chebyshev, _plan
from mavguide.guidance.planning.algorithm1 import PlanOptions, kernel_options, plan_landing, warm_up
from mavguide.guidance.planning.batch import plan_landings
from mavguide.model.gusts import generate_gusts
from mavguide.model.perturbation import WIND_MODELS
from mavguide.model.physics import Environment
from mavguide.reference.bvp import solve_reference, solve_reference_split
from mavguide.truth.evaluate import errors_at_end, evaluate_plan, simulate

RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])
VARIANTS = {"alg1-paper": PlanOptions.paper(), "alg1-cubic": PlanOptions(integration="cubic"),
            "alg1-spectral": PlanOptions(integration="spectral")}
DEFAULT_NAME = f"alg1-{PlanOptions().integration}"
METHODS = ("alg1-cubic", "alg1-spectral")


def random_case(rng):
    r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000])
    v0 = rng.uniform([-100, -100, -500], [100, 100, -300])
    return r0, v0


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def run_case(r0, v0, env, repeat, reference: bool):
    rows = {}
    for name, options in VARIANTS.items():
        plans = [plan_landing(r0, v0, RF, VF, env, options) for _ in range(repeat)]
        ev = evaluate_plan(plans[-1], RF, VF, env)
        plan = plans[-1]
        rows[name] = (statistics.median(p.compute_s for p in plans), plan.iterations, ev.eps_r, ev.eps_v,
                      plan.forcing.t.size)
        if name in METHODS:
            rows[f"time-{name}"] = _time_split(r0, v0, env, options, repeat) + (plan.iterations, plan.forcing.t.size)
    if not reference:
        return rows
    ref = solve_reference(r0, v0, RF, VF, env)
    eps = (np.nan, np.nan)
    if ref.usable:
        ev = errors_at_end(simulate(ref.control, ref.T, r0, v0, env)[0], RF, VF)
        eps = (ev.eps_r, ev.eps_v)
    rows["reference"] = (ref.compute_s, ref.status, *eps, ref.nodes)
    default = plan_landing(r0, v0, RF, VF, env, PlanOptions())
    split = solve_reference_split(r0, v0, RF, VF, env, T_expected=default.T)
    rows["gap"] = (default.cost / split.cost - 1.0 if split.success else np.nan, split.compute_s, split.status)
    return rows


def _time_split(r0, v0, env, options, repeat):
    """Medians of the whole plan, of its compiled part and of the compiled first step,
    timed in turn (so that the machine's load hits them alike)."""
    bc = np.stack([r0, v0, RF, VF])
    gusts = (env.gusts.t, env.gusts.w)
    args = (kernel_options(options), gusts, env.params, _chebyshev.tables())
    calls = (lambda: plan_landing(r0, v0, RF, VF, env, options), lambda: _plan.plan_cold(bc, 0.0, *args),
             lambda: _plan.first_step(bc, 0.0, gusts, env.params))
    times: list[list[float]] = [[], [], []]
    for _ in range(max(repeat, 3)):
        for call, sink in zip(calls, times, strict=True):
            sink.append(_median_time(call, 1))
    return tuple(statistics.median(x) for x in times)


def print_scenario(scenario, wind_model, results, reference: bool):
    ref_median = statistics.median(r[0] for r in results["reference"]) if reference else np.nan
    names = (*VARIANTS, "reference") if reference else tuple(VARIANTS)
    statuses = [r[1] for r in results.get("reference", [])]
    status_text = (f"{statuses.count(0)}/{statuses.count(1)}/{len(statuses) - statuses.count(0) - statuses.count(1)}"
                   if statuses else "")
    medians = {}
    for name in names:
        rows = results[name]
        medians[name] = median = statistics.median(r[0] for r in rows)
        iters = f"{np.mean([r[1] for r in rows]):.1f}" if name != "reference" else "-"
        print(f"{scenario:<5} {wind_model:<8} {name:<14} {median * 1e3:>9.3f} {ref_median / median:>9.1f} {iters:>6} "
              f"{np.mean([r[4] for r in rows]):>6.0f} {np.nanmean([r[2] for r in rows]):>13.3e} "
              f"{np.nanmean([r[3] for r in rows]):>15.3e} {status_text if name == 'reference' else '':>10}")
    speedup = medians["alg1-cubic"] / medians["alg1-spectral"]
    print(f"{scenario:<5} {wind_model:<8} spectral/cubic: {speedup:.1f}x faster "
          f"(median plan {medians['alg1-spectral'] * 1e3:.3f} ms against {medians['alg1-cubic'] * 1e3:.3f} ms)")
    for name in METHODS:
        rows = results[f"time-{name}"]  # (plan, kernels, first step, iterations, nodes)
        kernel = statistics.median(r[1] for r in rows)
        per_iter = statistics.median((r[1] - r[2]) / max(r[3] - 1, 1) for r in rows)
        per_node = statistics.median((r[1] - r[2]) / max(r[3] - 1, 1) / r[4] for r in rows)
        outside = statistics.median(1.0 - r[1] / r[0] for r in rows)
        print(f"{scenario:<5} {wind_model:<8} time {name:<14} kernels {kernel * 1e6:7.1f} us, "
              f"first step {statistics.median(r[2] for r in rows) * 1e6:5.1f} us, "
              f"{per_iter * 1e6:6.2f} us/iteration, {per_node * 1e9:6.1f} ns/node-iteration, "
              f"outside the kernels {outside * 100:4.1f} %")
    if reference:
        gaps = np.array([g[0] for g in results["gap"]])
        ok = np.isfinite(gaps)
        if ok.any():
            split_median = statistics.median(g[1] for g in results["gap"])
            print(f"{scenario:<5} {wind_model:<8} optimality gap of {DEFAULT_NAME} over the split reference: "
                  f"mean {np.mean(gaps[ok]) * 100:+.3f} %, "
                  f"min {np.min(gaps[ok]) * 100:+.3f} %, max {np.max(gaps[ok]) * 100:+.3f} % "
                  f"({ok.sum()}/{gaps.size} converged; split reference median {split_median:.2f} s)")
        else:
            print(f"{scenario:<5} {wind_model:<8} split reference: no converged case")


def replans(cases, wind_model):
    """Median compute time of the warm-started replans of closed-loop flights, per method."""
    out = {}
    for name in METHODS:
        times = []
        for r0, v0, truth in cases:
            settings = GuidanceSettings(options=VARIANTS[name])
            guidance = ClosedLoopGuidance(settings, Environment(wind_model=wind_model))  # gusts unknown to it
            fly(r0, v0, truth, guidance)
            times += guidance.stats.compute_s[1:]  # the first plan is cold
        out[name] = (statistics.median(times), len(times))
    return out


def batch(cases, options, size):
    """Per-case time of ``size`` cases in one plan_landings call and in separate calls."""
    picks = [cases[k % len(cases)] for k in range(size)]
    r0s, v0s, envs = (np.array([c[0] for c in picks]), np.array([c[1] for c in picks]), [c[2] for c in picks])
    plan_landings(r0s[:2], v0s[:2], RF, VF, envs[:2], options)  # load the kernels
    start = time.perf_counter()
    plan_landings(r0s, v0s, RF, VF, envs, options)
    together = (time.perf_counter() - start) / size
    start = time.perf_counter()
    for r0, v0, env in zip(r0s, v0s, envs, strict=True):
        plan_landing(r0, v0, RF, VF, env, options)
    apart = (time.perf_counter() - start) / size
    return together, apart


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scenarios", default=",".join(GUST_SCENARIOS))
    parser.add_argument("--wind-model", choices=(*WIND_MODELS, "all"), default=WIND_MODEL,
                        help="how the gusts enter the drag; all: each in turn (default %(default)s)")
    parser.add_argument("--replan-cases", type=int, default=2, help="closed-loop flights per scenario (0: none)")
    parser.add_argument("--batch", type=int, default=1000, help="cases of the batched planning (0: none)")
    parser.add_argument("--no-reference", action="store_true", help="skip the reference solvers (fast)")
    args = parser.parse_args(argv)
    models = tuple(WIND_MODELS) if args.wind_model == "all" else (args.wind_model,)
    reference = not args.no_reference
    warm_up()  # load (or compile) the kernels before anything is timed
    print(f"# default integration: {PlanOptions().integration}", file=sys.stderr)
    print(f"{'scen':<5} {'wind':<8} {'solver':<14} {'median ms':>9} {'ref/this':>9} {'iters':>6} {'nodes':>6} "
          f"{'mean eps_r m':>13} {'mean eps_v m/s':>15} {'ref 0/1/x':>10}")
    all_cases = []
    for wind_model in models:
        for s_index, scenario in enumerate(args.scenarios.split(",")):
            start = time.perf_counter()
            results: dict[str, list] = {}
            cases = []
            for k in range(args.cases):
                rng = np.random.default_rng([args.seed, s_index, k])
                r0, v0 = random_case(rng)
                env = Environment(gusts=generate_gusts(scenario, rng=rng), wind_model=wind_model)
                cases.append((r0, v0, env))
                for name, row in run_case(r0, v0, env, args.repeat, reference).items():
                    results.setdefault(name, []).append(row)
                print(f"\r{scenario}: case {k + 1}/{args.cases}", end="", file=sys.stderr, flush=True)
            print("\r", end="", file=sys.stderr)
            all_cases += cases
            print_scenario(scenario, wind_model, results, reference)
            if args.replan_cases:
                rep = replans(cases[:args.replan_cases], wind_model)
                cubic, spectral = rep["alg1-cubic"][0], rep["alg1-spectral"][0]
                print(f"{scenario:<5} {wind_model:<8} replan (warm, closed loop, {rep['alg1-cubic'][1]} plans): "
                      f"cubic {cubic * 1e3:.3f} ms, spectral {spectral * 1e3:.3f} ms, {cubic / spectral:.1f}x faster")
            print(f"# {scenario}/{wind_model}: {args.cases} cases in {time.perf_counter() - start:.1f} s",
                  file=sys.stderr)
    if args.batch and all_cases:
        for name in METHODS:
            together, apart = batch(all_cases, VARIANTS[name], args.batch)
            print(f"batch {name:<14} K = {args.batch}: {together * 1e6:.1f} us per case in one call, "
                  f"{apart * 1e6:.1f} us in separate calls ({apart / together:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
