"""``mavguide experiment``: the command line of :func:`mavguide.experiment.run_experiment`.

Every flag is checked before anything is written; a bad one gives a one-line
``mavguide experiment: error: ...`` and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from mavguide.cli.cluster import add_scheduler_arguments, check_scheduler_arguments
from mavguide.cli.common import ArgumentParser, add_wind_model_argument, fail, seed_type
from mavguide.defaults import GUST_SCENARIOS
from mavguide.experiment.settings import FULL, MAX_M, MAX_N, MAX_RUNS, MAX_WORKERS, QUICK, SOLVERS, Settings

PROG = "mavguide experiment"


def bounded_int(low: int, high: int) -> Callable[[str], int]:
    """argparse type: an integer from ``low`` to ``high``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer from {low} to {high} (got {text!r})") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be from {low} to {high} (got {value})")
        return value
    return parse


def int_list(low: int, high: int) -> Callable[[str], tuple[int, ...]]:
    """argparse type: comma-separated integers from ``low`` to ``high``, sorted, without repeats."""
    def parse(text: str) -> tuple[int, ...]:
        try:
            values = sorted({int(v) for v in text.split(",") if v.strip()})
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated integers (got {text!r})") from None
        if not values or values[0] < low or values[-1] > high:
            raise argparse.ArgumentTypeError(f"expected integers from {low} to {high} (got {text!r})")
        return tuple(values)
    return parse


def scenario_list(text: str) -> tuple[str, ...]:
    """argparse type: a comma-separated subset of the gust scenarios, in their canonical order."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names or any(s not in GUST_SCENARIOS for s in names):
        raise argparse.ArgumentTypeError(f"choose from {','.join(GUST_SCENARIOS)} (got {text!r})")
    # The canonical order, so that the report reads like the paper.
    return tuple(s for s in GUST_SCENARIOS if s in names)


def solver_list(text: str) -> tuple[str, ...]:
    """argparse type: a comma-separated subset of the solvers, in their canonical order."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names or any(s not in SOLVERS for s in names):
        raise argparse.ArgumentTypeError(f"choose from {','.join(SOLVERS)} (got {text!r})")
    return tuple(s for s in SOLVERS if s in names)


def folder(text: str) -> Path:
    """argparse type: an output folder (not the empty string, which would mean here)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder name")
    return Path(text)


def build_parser() -> ArgumentParser:
    p = ArgumentParser(
        prog=PROG,
        description="Reproduce the paper's Section 5 Monte Carlo (Figs. 2-12, Tables 2-4) "
                    "with Algorithm 1, the solve_bvp reference solver and the split reference.")
    runs = bounded_int(1, MAX_RUNS)
    p.add_argument("--out", required=True, type=folder, metavar="DIR",
                   help="output folder (created; a rerun resumes it)")
    p.add_argument("--runs", type=runs, default=None,
                   help=f"random cases per scenario, at most {MAX_RUNS} "
                        f"(default {FULL.runs}; --quick: {QUICK.runs})")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of all random draws (default 0)")
    p.add_argument("--quick", action="store_true",
                   help=f"a small run: {QUICK.runs} cases per scenario and a short convergence sweep; most "
                        "of its cost is the one-piece reference's gusty cases, which run to its node limit "
                        "at 4-6 s of CPU each (--solvers without 'reference' is much quicker); 94 s of "
                        "wall time on two cores at load 1-2 on a warm kernel cache (docs/experiment.md)")
    add_scheduler_arguments(p, bounded_int(1, MAX_WORKERS), MAX_WORKERS)
    p.add_argument("--scenarios", type=scenario_list, default=GUST_SCENARIOS,
                   help=f"comma-separated subset of {','.join(GUST_SCENARIOS)} (default all)")
    p.add_argument("--solvers", type=solver_list, default=SOLVERS,
                   help=f"comma-separated subset of {','.join(SOLVERS)} to run (default all; the convergence "
                        "study runs the Algorithm 1 variants chosen). A rerun with other solvers adds their rows "
                        "to the same folder")
    add_wind_model_argument(p, "how the gusts enter the drag in the tables (Algorithm 1 also runs under "
                               "the other model, for the comparison with the paper)")
    p.add_argument("--skip-convergence", action="store_true", help="skip the convergence study (Figs. 2-3)")
    p.add_argument("--convergence-runs", type=runs, default=None,
                   help=f"random cases per convergence point, at most {MAX_RUNS} "
                        f"(default {FULL.convergence_runs}; --quick: {QUICK.convergence_runs})")
    p.add_argument("--n-values", type=int_list(1, MAX_N), default=None, metavar="N,N,...",
                   help=f"values of N (1 to {MAX_N}) of the sweep at M = 100 (default "
                        f"{','.join(map(str, FULL.n_values))})")
    p.add_argument("--m-values", type=int_list(2, MAX_M), default=None, metavar="M,M,...",
                   help=f"values of M (2 to {MAX_M}) of the sweep at N = 100 (default "
                        f"{','.join(map(str, FULL.m_values))})")
    return p


def resolve_settings(args: argparse.Namespace) -> Settings:
    """The settings of a command line (``--quick`` is a preset; explicit flags win)."""
    preset = QUICK if args.quick else FULL

    def pick(value, default):
        return default if value is None else value

    return Settings(
        runs=pick(args.runs, preset.runs), seed=args.seed, scenarios=tuple(args.scenarios),
        convergence=not args.skip_convergence,
        convergence_runs=pick(args.convergence_runs, preset.convergence_runs),
        n_values=pick(args.n_values, preset.n_values), m_values=pick(args.m_values, preset.m_values),
        wind_model=args.wind_model,
    )


def _log(message: str) -> None:
    print(f"{PROG}: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    scheduler = check_scheduler_arguments(parser, args)
    settings = resolve_settings(args)
    from mavguide.executor import ExecutorError, clock  # Dask and the solvers: not for --help
    from mavguide.experiment.run import run_experiment
    from mavguide.experiment.tables import FolderError

    try:
        result = run_experiment(settings, args.out, args.workers, scheduler=scheduler, solvers=args.solvers,
                                command=argv, log=_log)
    except (FolderError, ExecutorError) as exc:
        return fail(PROG, str(exc))
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; the finished rows are saved in {args.out}. "
              "Rerun the same command to resume.", file=sys.stderr)
        return 130
    if result.figure_note:
        _log(result.figure_note)
    _log(f"wrote {result.report} ({result.rows_written} new rows, {clock(result.wall_s)} wall)")
    if result.tasks_lost:
        return fail(PROG, f"{result.tasks_lost} task(s) lost: every worker that ran them died (out of memory?); "
                          f"the finished rows are saved in {args.out}; rerun the same command to resume", code=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
