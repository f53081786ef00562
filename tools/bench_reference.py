#!/usr/bin/env python3
"""Benchmark: the split reference beside the one-piece reference, on the experiment's cases.

For each scenario, on cases 0..n-1 of ``mavguide experiment`` (seed 0, the same
draws), in one process, this prints per solver the median and maximum solve
time (wall, as the experiment's ``compute_s``), the median CPU time (the machine
is shared: wall time grows with the load, CPU time little), how many cases
converged / missed the tolerance / failed, and the mean mesh nodes.
``--initial-nodes`` and ``--tol`` repeat the split reference at
other initial meshes (nodes per piece) and tolerances, the measurement that
chose the defaults; each such line also gives the largest relative cost
difference to the default's solution on the cases both converged.

    python tools/bench_reference.py [--cases 10] [--scenarios none,uni,any] [--initial-nodes 4,8,16]
                                    [--tol 1e-5] [--no-one-piece]
"""
from __future__ import annotations

import argparse
import statistics
import time

from mavguide.defaults import GUST_SCENARIOS
from mavguide.experiment.cases import R_F, V_F, draw_case
from mavguide.guidance.planning.algorithm1 import warm_up
from mavguide.reference import split
from mavguide.reference.bvp import solve_reference, solve_reference_split


def run(solve, cases) -> list:
    """The solutions, each with the CPU time of its solve (``cpu_s``; the machine is shared)."""
    out = []
    for c in cases:
        start = time.process_time()
        sol = solve(c)
        out.append((sol, time.process_time() - start))
    return out


def line(name: str, runs, base=None) -> str:
    sols = [s for s, _ in runs]
    times = [s.compute_s for s in sols]
    cpu = [c for _, c in runs]
    ok = sum(s.status == 0 for s in sols)
    not_conv = sum(s.status == 1 for s in sols)
    text = (f"  {name:<28} median {statistics.median(times):7.3f} s  max {max(times):7.3f} s  "
            f"converged {ok}/{len(sols)}  tolerance not met {not_conv}  failed {len(sols) - ok - not_conv}  "
            f"nodes {statistics.fmean(s.nodes for s in sols):6.0f}  CPU median {statistics.median(cpu):6.3f} s")
    if base is not None:
        diffs = [abs(s.cost / b.cost - 1.0) for s, (b, _) in zip(sols, base, strict=True) if s.success and b.success]
        text += f"  max |cost / default - 1| {max(diffs):.1e}" if diffs else "  no common converged case"
    return text


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=10)
    p.add_argument("--scenarios", default=",".join(GUST_SCENARIOS))
    p.add_argument("--initial-nodes", default="", help="comma-separated nodes per piece to compare")
    p.add_argument("--tol", default="", help="comma-separated tolerances to compare")
    p.add_argument("--no-one-piece", action="store_true", help="skip the one-piece reference")
    args = p.parse_args()
    warm_up()
    calm = draw_case(0, 0, 0, "none")
    solve_reference_split(calm.r0, calm.v0, R_F, V_F, calm.env)  # scipy's lazy imports, outside the timings
    for scenario in args.scenarios.split(","):
        cases = [draw_case(0, GUST_SCENARIOS.index(scenario), k, scenario) for k in range(args.cases)]
        print(f"{scenario}: {len(cases)} cases")

        def split_solve(c, **kw):
            return solve_reference_split(c.r0, c.v0, R_F, V_F, c.env, **kw)

        base = run(split_solve, cases)
        print(line(f"split (tol 1e-5, {split.INITIAL_NODES}/piece)", base))
        for n in (int(v) for v in args.initial_nodes.split(",") if v):
            print(line(f"split ({n}/piece)", run(lambda c, n=n: split_solve(c, initial_nodes=n), cases), base))
        for tol in (float(v) for v in args.tol.split(",") if v):
            print(line(f"split (tol {tol:g})", run(lambda c, tol=tol: split_solve(c, tol=tol), cases), base))
        if not args.no_one_piece:
            print(line("one piece (solve_bvp)", run(lambda c: solve_reference(c.r0, c.v0, R_F, V_F, c.env),
                                                    cases)))


if __name__ == "__main__":
    main()
