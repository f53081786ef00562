"""``mavguide plan``: one landing plan by Algorithm 1 or the reference solver.

Prints one JSON object (``--json``) or a short table. The JSON fields are a
contract other parts rely on: ``T``, ``a0``, ``a1`` (ENU, absent for the
reference solver), ``iterations``, ``compute_s`` (median of ``--repeat`` solves,
the solve alone), ``cost``, ``eps_r``, ``eps_v``, ``eps_r_xyz``, ``eps_v_xyz``
(true-dynamics errors, Eq. 33), ``status``, ``message``, ``success``, ``wind`` and
``wind_model``.
``success`` is true for a usable plan: Algorithm 1 converged or ran its N
iterations (status 0 or 1); the reference converged (status 0; its status 1
means the tolerance was not met, and its last iterate is still evaluated).
"""
from __future__ import annotations

import json
import statistics

from mavguide.cli.common import ArgumentParser, add_wind_model_argument, fail, finite_float, int_range, seed_type
from mavguide.defaults import (
    GUST_SCENARIOS,
    PLAN_INTEGRATION,
    PLAN_INTEGRATION_METHODS,
    TARGET_POSITION,
    TARGET_VELOCITY,
)

PROG = "mavguide plan"
#: Sizes a plan can take without running the machine out of memory (each node holds ~100 bytes
#: per iteration; a million nodes is far past where the integration error stops falling).
MAX_ITERATIONS = 10_000
MAX_NODES = 1_000_000
MAX_REPEAT = 10_000


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Plan one energy-optimal landing (paper frame: ENU, pad at the origin).")
    p.add_argument("--r0", nargs=3, type=finite_float, required=True, metavar=("X", "Y", "Z"),
                   help="initial position (m)")
    p.add_argument("--v0", nargs=3, type=finite_float, required=True, metavar=("VX", "VY", "VZ"),
                   help="initial velocity (m/s)")
    p.add_argument("--rf", nargs=3, type=finite_float, default=list(TARGET_POSITION), metavar=("X", "Y", "Z"),
                   help="target position (default %(default)s)")
    p.add_argument("--vf", nargs=3, type=finite_float, default=list(TARGET_VELOCITY), metavar=("VX", "VY", "VZ"),
                   help="target velocity (default %(default)s)")
    p.add_argument("--wind", choices=GUST_SCENARIOS, default="none", help="gust scenario (default none)")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of the gust profile (default 0)")
    add_wind_model_argument(p)
    p.add_argument("--N", type=int_range(0, MAX_ITERATIONS), default=50,
                   help="linear solutions, the autonomous one included (default 50; 0 or 1: autonomous only)")
    p.add_argument("--M", type=int_range(2, MAX_NODES), default=1000,
                   help=f"time nodes of the uniform-node methods (--integration cubic and the others, "
                        f"--paper), 2 to {MAX_NODES} (default 1000; the spectral default picks its own)")
    p.add_argument("--integration", choices=PLAN_INTEGRATION_METHODS, default=PLAN_INTEGRATION,
                   help="how the sampled perturbation is integrated (default %(default)s)")
    p.add_argument("--tol", type=finite_float, default=None,
                   help="stopping tolerance (default 1e-10; the paper variant has none)")
    p.add_argument("--paper", action="store_true",
                   help="the paper's plain variant: fixed N, uniform nodes, trapezoidal rule")
    p.add_argument("--solver", choices=("alg1", "bvp", "bvp-split"), default="alg1",
                   help="Algorithm 1, the solve_bvp reference, or the split reference (one collocation "
                        "segment per gust piece)")
    p.add_argument("--repeat", type=int_range(1, MAX_REPEAT), default=1,
                   help="solve K times and report the median compute time")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    problem = _check(args)
    if isinstance(problem, str):
        return fail(PROG, problem)
    import numpy as np  # the numerics load once the command line is checked (--help needs none)

    from mavguide.model.gusts import generate_gusts
    from mavguide.model.physics import Environment

    env = Environment(gusts=generate_gusts(args.wind, args.seed), wind_model=args.wind_model)
    r0, v0, rf, vf = (np.array(x, dtype=float) for x in (args.r0, args.v0, args.rf, args.vf))
    result = _solve_alg1(args, env, r0, v0, rf, vf) if args.solver == "alg1" else _solve_bvp(args, env, r0, v0, rf, vf)
    result["success"] = result["eps_r"] is not None and (result["status"] == 0 or
                                                         (args.solver == "alg1" and result["status"] == 1))
    result["wind"] = env.gusts.to_dict()
    result["wind_model"] = env.wind_model
    if args.json:
        print(json.dumps(result))
    else:
        _print_table(result)
    return 0 if result["success"] else 1


def _check(args):
    if args.r0[2] <= 0.0:
        return f"--r0: altitude z0 must be positive (got {args.r0[2]:g})"
    if args.tol is not None and args.tol <= 0.0:
        return f"--tol must be positive (got {args.tol:g})"
    if args.paper and args.tol is not None:
        return "--paper runs a fixed N: it takes no --tol"
    if args.paper and args.integration != PLAN_INTEGRATION:
        return "--paper integrates with the trapezoidal rule: it takes no --integration"
    return None


def _options(args):
    from mavguide.guidance.planning.algorithm1 import PlanOptions

    if args.paper:
        return PlanOptions.paper(N=args.N, M=args.M)
    if args.tol is None:
        return PlanOptions(N=args.N, M=args.M, integration=args.integration)
    return PlanOptions(N=args.N, M=args.M, tol=args.tol, integration=args.integration)


def _solve_alg1(args, env, r0, v0, rf, vf) -> dict:
    from mavguide.guidance.planning.algorithm1 import plan_landing
    from mavguide.truth.evaluate import evaluate_control

    options = _options(args)
    plans = [plan_landing(r0, v0, rf, vf, env, options) for _ in range(args.repeat)]
    plan = plans[-1]
    out = {
        "solver": "alg1", "variant": "paper" if args.paper else "default",
        "N": args.N, "M": args.M, "tol": options.tol,
        "T": plan.T, "a0": plan.a0.tolist(), "a1": plan.a1.tolist(),
        "iterations": plan.iterations, "T_history": plan.T_history.tolist(),
        "compute_s": statistics.median(p.compute_s for p in plans),
        "cost": plan.cost, "status": plan.status, "message": plan.message,
    }
    if plan.success:
        out.update(_error_fields(evaluate_control(plan.T, plan.a0, plan.a1, r0, v0, rf, vf, env)))
    else:
        out.update(_error_fields(None))
    return out


def _solve_bvp(args, env, r0, v0, rf, vf) -> dict:
    from mavguide.reference.bvp import solve_reference, solve_reference_split  # scipy: only for these solvers
    from mavguide.truth.evaluate import errors_at_end, simulate

    solve = solve_reference_split if args.solver == "bvp-split" else solve_reference
    sols = [solve(r0, v0, rf, vf, env) for _ in range(args.repeat)]
    sol = sols[-1]
    out = {
        "solver": args.solver, "T": sol.T if sol.usable else None, "nodes": sol.nodes,
        "iterations": None, "compute_s": statistics.median(s.compute_s for s in sols),
        "cost": sol.cost if sol.usable else None, "status": sol.status, "message": sol.message,
    }
    if sol.usable:
        y_T, _ = simulate(sol.control, sol.T, r0, v0, env)
        out.update(_error_fields(errors_at_end(y_T, rf, vf)))
    else:
        out.update(_error_fields(None))
    return out


def _error_fields(evaluation) -> dict:
    if evaluation is None:
        return {"eps_r": None, "eps_v": None, "eps_r_xyz": None, "eps_v_xyz": None}
    return {
        "eps_r": evaluation.eps_r, "eps_v": evaluation.eps_v,
        "eps_r_xyz": evaluation.eps_r_xyz.tolist(), "eps_v_xyz": evaluation.eps_v_xyz.tolist(),
    }


def _print_table(result: dict) -> None:
    def fmt(x):
        if x is None:
            return "-"
        if isinstance(x, list):
            return "  ".join(f"{v:+.4e}" for v in x)
        return f"{x:.6g}" if isinstance(x, float) else str(x)

    rows = [("solver", result["solver"]), ("status", f"{result['status']} ({result['message']})"),
            ("T (s)", result["T"]), ("cost (m^2/s^3)", result["cost"]),
            ("iterations", result["iterations"]), ("compute (s)", result["compute_s"]),
            ("eps_r (m)", result["eps_r"]), ("eps_v (m/s)", result["eps_v"]),
            ("eps_r xyz (m)", result["eps_r_xyz"]), ("eps_v xyz (m/s)", result["eps_v_xyz"])]
    if "a0" in result:
        rows[4:4] = [("a0 (m/s^2)", result["a0"]), ("a1 (m/s^3)", result["a1"])]
    for name, value in rows:
        print(f"{name:<17} {fmt(value)}")
