"""``mavguide experiment``: the paper's Section 5 Monte Carlo, beside the reference solver.

Runs, in a process pool (spawn start method, every core by default):

- the convergence study (Figs. 2-3): mean ``eps_r`` and ``eps_v`` of Algorithm 1
  against ``N`` (at ``M = 100``) and against ``M`` (at ``N = 100``), random
  initial conditions and random-direction gusts, for the paper's plain variant
  and for our default variant;
- the three scenarios (Tables 2-4): no wind, unidirectional and random-direction
  gusts; each random case solved by Algorithm 1 (paper variant, N = 50,
  M = 1000), Algorithm 1 (our default) and the ``solve_bvp`` reference, every
  plan flown in the true dynamics to get its landing error (Eq. 33).

Every finished row is appended to a CSV in the output folder at once, so an
interrupted run loses only the solves in flight; rerunning the same command
resumes. Case ``k`` of scenario ``s`` draws from ``default_rng([seed, s, k])``,
so neither the resume nor the number of workers changes any number.

At the end it writes ``report.md`` (see :mod:`mavguide.experiment.report`) and
the PNG figures (see :mod:`mavguide.experiment.plots`).
"""
from __future__ import annotations

import csv
import json
import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mavguide.guidance.algorithm1 import PlanOptions, plan_landing
from mavguide.cli.common import ArgumentParser, fail, seed_type
from mavguide.truth.evaluate import errors_at_end, evaluate_plan, simulate
from mavguide.model.gusts import SCENARIOS, generate_gusts
from mavguide.model.physics import Environment
from mavguide.reference.bvp import solve_reference

PROG = "mavguide experiment"
SETTINGS_FORMAT = 1

# Target and initial-condition box of the paper (DESIGN.md section 3, Eq. 41).
R_F = np.zeros(3)
V_F = np.array([0.0, 0.0, -0.1])
R0_LOW, R0_HIGH = np.array([-1000.0, -1000.0, 8000.0]), np.array([1000.0, 1000.0, 10000.0])
V0_LOW, V0_HIGH = np.array([-100.0, -100.0, -500.0]), np.array([100.0, 100.0, -300.0])

# Random stream of the convergence cases: apart from the scenarios' 0, 1, 2.
CONVERGENCE_STREAM = 10

SOLVERS = ("alg1-paper", "alg1-default", "reference")
ALG1_VARIANTS = ("alg1-paper", "alg1-default")
SOLVER_LABELS = {
    "alg1-paper": "Alg. 1, paper variant",
    "alg1-default": "Alg. 1, our default",
    "reference": "reference (solve_bvp)",
}

# Outcome of a row: "ok" (converged / ran its N iterations), "not_converged"
# (reference: tolerance not met, last iterate kept and evaluated, like bvp4c's
# warning), "failed" (no usable solution: listed in the report, never dropped).
USABLE = ("ok", "not_converged")

RESULT_FIELDS = (
    "scenario", "case", "solver", "status", "outcome", "message", "T", "cost", "compute_s",
    "iterations", "nodes", "eps_r", "eps_v", "eps_rx", "eps_ry", "eps_rz", "eps_vx", "eps_vy",
    "eps_vz", "x0", "y0", "z0", "vx0", "vy0", "vz0", "land_x", "land_y",
)
RESULT_KEY = ("scenario", "case", "solver")
CONVERGENCE_FIELDS = (
    "sweep", "variant", "N", "M", "case", "status", "outcome", "T", "iterations",
    "compute_s", "eps_r", "eps_v",
)
CONVERGENCE_KEY = ("sweep", "variant", "N", "M", "case")
INT_FIELDS = ("case", "status", "iterations", "nodes", "N", "M")
TEXT_FIELDS = ("scenario", "solver", "outcome", "message", "sweep", "variant")

QUICK = {"runs": 20, "convergence_runs": 20, "n_values": (1, 2, 3, 5, 10, 20, 50, 100),
         "m_values": (10, 30, 100, 300, 1000, 3000)}
FULL = {"runs": 1000, "convergence_runs": 1000,
        "n_values": (1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 50, 70, 100),
        "m_values": (10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)}


class UsageError(Exception):
    """A problem with the command line or the output folder (one line, exit 2)."""


# ----------------------------------------------------------------------------
# Settings


@dataclass(frozen=True)
class Settings:
    """Everything that determines the numbers; stored as ``settings.json``.

    The number of workers is not a setting: it changes no number.
    """

    runs: int
    seed: int
    scenarios: tuple[str, ...]
    convergence: bool
    convergence_runs: int
    n_values: tuple[int, ...]
    m_values: tuple[int, ...]
    table_N: int = 50  # Algorithm 1 for Tables 2-4 (the paper's choice)
    table_M: int = 1000
    sweep_M: int = 100  # M held fixed while N varies (Fig. 2)
    sweep_N: int = 100  # N held fixed while M varies (Fig. 3)
    convergence_scenario: str = "any"
    format: int = SETTINGS_FORMAT

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def alg1_options(variant: str, N: int, M: int) -> PlanOptions:
    """Algorithm 1 options of a variant: the paper's plain one or our default."""
    return PlanOptions.paper(N=N, M=M) if variant == "alg1-paper" else PlanOptions(N=N, M=M)


def build_parser() -> ArgumentParser:
    p = ArgumentParser(
        prog=PROG,
        description="Reproduce the paper's Section 5 Monte Carlo (Figs. 2-12, Tables 2-4) "
                    "with Algorithm 1 and the solve_bvp reference solver.")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; a rerun resumes it)")
    p.add_argument("--runs", type=int, default=None,
                   help=f"random cases per scenario (default {FULL['runs']}; --quick: {QUICK['runs']})")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of all random draws (default 0)")
    p.add_argument("--quick", action="store_true",
                   help="a small run that finishes in about a minute on two cores")
    p.add_argument("--workers", type=int, default=None,
                   help=f"worker processes (default: every core, here {os.cpu_count()})")
    p.add_argument("--scenarios", default=",".join(SCENARIOS),
                   help=f"comma-separated subset of {','.join(SCENARIOS)} (default all)")
    p.add_argument("--skip-convergence", action="store_true", help="skip the convergence study (Figs. 2-3)")
    p.add_argument("--convergence-runs", type=int, default=None,
                   help=f"random cases per convergence point (default {FULL['convergence_runs']}; "
                        f"--quick: {QUICK['convergence_runs']})")
    p.add_argument("--n-values", default=None, metavar="N,N,...",
                   help="values of N of the sweep at M = 100 (default "
                        f"{','.join(map(str, FULL['n_values']))})")
    p.add_argument("--m-values", default=None, metavar="M,M,...",
                   help="values of M of the sweep at N = 100 (default "
                        f"{','.join(map(str, FULL['m_values']))})")
    return p


def resolve_settings(args) -> Settings:
    """The settings of a command line (``--quick`` is a preset; explicit flags win)."""
    preset = QUICK if args.quick else FULL
    runs = preset["runs"] if args.runs is None else args.runs
    conv_runs = preset["convergence_runs"] if args.convergence_runs is None else args.convergence_runs
    if runs < 1:
        raise UsageError(f"--runs must be at least 1 (got {runs})")
    if conv_runs < 1:
        raise UsageError(f"--convergence-runs must be at least 1 (got {conv_runs})")
    if args.seed < 0:
        raise UsageError(f"--seed must be non-negative (got {args.seed})")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1 (got {args.workers})")
    return Settings(
        runs=runs, seed=args.seed, scenarios=_parse_scenarios(args.scenarios),
        convergence=not args.skip_convergence, convergence_runs=conv_runs,
        n_values=_parse_ints("--n-values", args.n_values, preset["n_values"], 1),
        m_values=_parse_ints("--m-values", args.m_values, preset["m_values"], 2),
    )


def _parse_scenarios(text: str) -> tuple[str, ...]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in SCENARIOS]
    if not names or unknown:
        raise UsageError(f"--scenarios: choose from {','.join(SCENARIOS)} (got {text!r})")
    # Keep the canonical order so that the report reads like the paper.
    return tuple(s for s in SCENARIOS if s in names)


def _parse_ints(flag: str, text: str | None, default: tuple[int, ...], minimum: int) -> tuple[int, ...]:
    if text is None:
        return default
    try:
        values = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise UsageError(f"{flag}: expected comma-separated integers (got {text!r})") from None
    if not values or values[0] < minimum:
        raise UsageError(f"{flag}: expected integers >= {minimum} (got {text!r})")
    return tuple(values)


# ----------------------------------------------------------------------------
# Random cases and the solves (these run in the worker processes)


@dataclass(frozen=True)
class Case:
    """One random landing: initial state and gust profile."""

    r0: np.ndarray
    v0: np.ndarray
    env: Environment


def draw_case(seed: int, stream: int, k: int, scenario: str) -> Case:
    """Case ``k`` of a random stream, reproducible on its own (Eq. 41 box)."""
    rng = np.random.default_rng([seed, stream, k])
    r0 = rng.uniform(R0_LOW, R0_HIGH)
    v0 = rng.uniform(V0_LOW, V0_HIGH)
    return Case(r0, v0, Environment(gusts=generate_gusts(scenario, rng=rng)))


@dataclass(frozen=True)
class CaseTask:
    """One solver on one case of a scenario: one row of ``results.csv``."""

    seed: int
    scenario: str
    case: int
    solver: str
    N: int
    M: int
    table: str = field(default="results", init=False)

    @property
    def kind(self) -> str:
        return f"{self.solver}/{'calm' if self.scenario == 'none' else 'gusts'}"

    @property
    def prior_s(self) -> float:
        """Rough wall time before any is measured (for the first time-left estimate)."""
        if self.solver == "reference":
            return 0.1 if self.scenario == "none" else 2.0
        return 0.03

    def keys(self) -> list[tuple[str, ...]]:
        return [(self.scenario, str(self.case), self.solver)]

    def run(self) -> list[dict]:
        case = draw_case(self.seed, SCENARIOS.index(self.scenario), self.case, self.scenario)
        row = {"scenario": self.scenario, "case": self.case, "solver": self.solver}
        row.update(zip(("x0", "y0", "z0"), case.r0))
        row.update(zip(("vx0", "vy0", "vz0"), case.v0))
        try:
            row.update(self._solve(case))
        except Exception as exc:  # noqa: BLE001 - a crash is a listed failure, not a lost case
            row.update(status=-1, outcome="failed", message=f"{type(exc).__name__}: {exc}")
        return [row]

    def _solve(self, case: Case) -> dict:
        if self.solver == "reference":
            return _solve_reference(case)
        options = alg1_options(self.solver, self.N, self.M)
        plan = plan_landing(case.r0, case.v0, R_F, V_F, case.env, options)
        out = {"status": plan.status, "message": plan.message, "T": plan.T, "cost": plan.cost,
               "compute_s": plan.compute_s, "iterations": plan.iterations}
        if not plan.success:
            return out | {"outcome": "failed"}
        return out | {"outcome": "ok"} | _error_fields(evaluate_plan(plan, R_F, V_F, case.env))


def _solve_reference(case: Case) -> dict:
    sol = solve_reference(case.r0, case.v0, R_F, V_F, case.env)
    out = {"status": sol.status, "message": sol.message, "compute_s": sol.compute_s, "nodes": sol.nodes}
    if not sol.usable:
        return out | {"outcome": "failed"}
    y_T, _ = simulate(sol.control, sol.T, case.r0, case.v0, case.env)
    out |= {"T": sol.T, "cost": sol.cost, "outcome": "ok" if sol.success else "not_converged"}
    return out | _error_fields(errors_at_end(y_T, R_F, V_F))


def _error_fields(ev) -> dict:
    out = {"eps_r": ev.eps_r, "eps_v": ev.eps_v, "land_x": ev.r_T[0], "land_y": ev.r_T[1]}
    out.update(zip(("eps_rx", "eps_ry", "eps_rz"), ev.eps_r_xyz))
    out.update(zip(("eps_vx", "eps_vy", "eps_vz"), ev.eps_v_xyz))
    return out


@dataclass(frozen=True)
class SweepTask:
    """One Algorithm 1 variant on one convergence case, at several (N, M) points."""

    seed: int
    sweep: str  # "N" or "M": the parameter that varies
    variant: str
    case: int
    points: tuple[tuple[int, int], ...]  # (N, M)
    scenario: str = "any"
    table: str = field(default="convergence", init=False)

    @property
    def kind(self) -> str:
        return f"sweep-{self.sweep}/{self.variant}"

    @property
    def prior_s(self) -> float:
        """Rough wall time: the true-dynamics check plus a plan that grows with N * M."""
        return sum(0.015 + 1.5e-7 * N * M for N, M in self.points)

    def keys(self) -> list[tuple[str, ...]]:
        return [(self.sweep, self.variant, str(N), str(M), str(self.case)) for N, M in self.points]

    def run(self) -> list[dict]:
        case = draw_case(self.seed, CONVERGENCE_STREAM, self.case, self.scenario)
        return [self._point(case, N, M) for N, M in self.points]

    def _point(self, case: Case, N: int, M: int) -> dict:
        row = {"sweep": self.sweep, "variant": self.variant, "N": N, "M": M, "case": self.case}
        try:
            plan = plan_landing(case.r0, case.v0, R_F, V_F, case.env, alg1_options(self.variant, N, M))
            row |= {"status": plan.status, "T": plan.T, "iterations": plan.iterations,
                    "compute_s": plan.compute_s, "outcome": "ok" if plan.success else "failed"}
            if plan.success:
                ev = evaluate_plan(plan, R_F, V_F, case.env)
                row |= {"eps_r": ev.eps_r, "eps_v": ev.eps_v}
        except Exception:  # noqa: BLE001 - counted as a failed point in the report
            row |= {"status": -1, "outcome": "failed"}
        return row


def run_task(task) -> tuple[list[dict], float]:
    """Worker entry point: the task's rows and its wall time (for the time estimate)."""
    start = time.perf_counter()
    rows = task.run()
    return rows, time.perf_counter() - start


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: let the main process alone handle
    # it, so that the workers finish quietly instead of printing tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def build_tasks(settings: Settings) -> list:
    """All tasks of a run, the slowest kinds first (better load balance)."""
    tasks = []
    for solver in ("reference", *ALG1_VARIANTS):
        for scenario in sorted(settings.scenarios, key=lambda s: s == "none"):
            tasks += [CaseTask(settings.seed, scenario, k, solver, settings.table_N, settings.table_M)
                      for k in range(settings.runs)]
    if settings.convergence:
        sweeps = {"M": tuple((settings.sweep_N, M) for M in settings.m_values),
                  "N": tuple((N, settings.sweep_M) for N in settings.n_values)}
        for sweep, points in sweeps.items():
            for variant in ALG1_VARIANTS:
                tasks += [SweepTask(settings.seed, sweep, variant, k, points, settings.convergence_scenario)
                          for k in range(settings.convergence_runs)]
    return tasks


def pending_tasks(tasks: list, done: dict[str, set]) -> list:
    """The tasks (or the points of sweep tasks) whose rows are not in the CSVs yet."""
    out = []
    for task in tasks:
        seen = done[task.table]
        if isinstance(task, SweepTask):
            points = tuple(p for p, key in zip(task.points, task.keys()) if key not in seen)
            if points:
                out.append(SweepTask(task.seed, task.sweep, task.variant, task.case, points, task.scenario))
        elif task.keys()[0] not in seen:
            out.append(task)
    return out


# ----------------------------------------------------------------------------
# CSV tables: append as rows finish, repair a torn last line on resume


@dataclass
class CsvTable:
    """An append-only CSV of rows with a key (the resume unit)."""

    path: Path
    fields: tuple[str, ...]
    key_fields: tuple[str, ...]

    def key(self, row: dict) -> tuple[str, ...]:
        return tuple(str(row[f]) for f in self.key_fields)

    def repair(self) -> tuple[set, int]:
        """Drop a torn or malformed tail; return the keys present and lines dropped."""
        if not self.path.exists():
            self.path.write_text(",".join(self.fields) + "\n")
            return set(), 0
        text = self.path.read_text()
        lines = text.splitlines(keepends=True)
        if not lines or lines[0].rstrip("\r\n").split(",") != list(self.fields):
            raise UsageError(f"{self.path} does not have the expected header; use another --out")
        good, dropped = [lines[0]], 0
        for line in lines[1:]:
            # A line without its newline was cut mid-write (Ctrl-C, kill, full disk).
            if line.endswith("\n") and self._parse(line) is not None:
                good.append(line)
            else:
                dropped += 1
        if dropped:
            self.path.write_text("".join(good))
        keys = {self.key(self._parse(line)) for line in good[1:]}
        return keys, dropped

    def _parse(self, line: str) -> dict | None:
        values = next(csv.reader([line]), [])
        if len(values) != len(self.fields):
            return None
        try:
            return {f: _from_text(f, v) for f, v in zip(self.fields, values)}
        except ValueError:
            return None

    def read(self) -> list[dict]:
        """Every row, typed (floats, ints, text); missing numbers are NaN / None."""
        with self.path.open(newline="") as handle:
            reader = csv.reader(handle)
            next(reader)
            return [{f: _from_text(f, v) for f, v in zip(self.fields, values)} for values in reader]

    def open_append(self):
        return self.path.open("a", newline="")


def _from_text(name: str, text: str):
    if name in TEXT_FIELDS:
        return text
    if name in INT_FIELDS:
        return int(text) if text else None
    return float(text) if text else float("nan")


def _to_text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value).replace("\n", " ").replace("\r", " ")


def make_tables(out: Path) -> dict[str, CsvTable]:
    return {
        "results": CsvTable(out / "results.csv", RESULT_FIELDS, RESULT_KEY),
        "convergence": CsvTable(out / "convergence.csv", CONVERGENCE_FIELDS, CONVERGENCE_KEY),
    }


def prepare_folder(out: Path, settings: Settings) -> None:
    """Create ``out`` with ``settings.json``, or check that it holds the same settings."""
    path = out / "settings.json"
    try:
        out.mkdir(parents=True, exist_ok=True)
        if path.exists():
            stored = json.loads(path.read_text())
            if stored != settings.to_json():
                raise UsageError(f"{out} holds a run with different settings ({_differences(stored, settings.to_json())}); "
                                 "rerun with the same settings to resume, or use another --out")
        elif (out / "results.csv").exists() or (out / "convergence.csv").exists():
            raise UsageError(f"{out} holds results but no settings.json; use another --out")
        else:
            path.write_text(json.dumps(settings.to_json(), indent=2) + "\n")
    except json.JSONDecodeError:
        raise UsageError(f"{path} is not valid JSON; use another --out") from None
    except OSError as exc:
        raise UsageError(f"cannot write to {out}: {exc.strerror or exc}") from None


def _differences(stored: dict, current: dict) -> str:
    names = sorted(set(stored) | set(current))
    diffs = [f"{n}: {stored.get(n)!r} there, {current.get(n)!r} now" for n in names if stored.get(n) != current.get(n)]
    return "; ".join(diffs)


# ----------------------------------------------------------------------------
# Progress bar with an estimate of the time left


@dataclass
class Progress:
    """Progress bar on stderr; the time left is learned per kind of task.

    Tasks differ by orders of magnitude (a reference solve in gusts takes about
    a second, an Algorithm 1 solve a hundredth), so the estimate uses the mean
    wall time seen so far for each kind, with a rough prior before the first.
    """

    pending: dict[str, int]  # kind -> tasks left
    priors: dict[str, float]  # kind -> mean prior wall time of its tasks
    workers: int
    stream: object = field(default=sys.stderr)
    start: float = field(default_factory=time.monotonic)
    seen: dict[str, list] = field(default_factory=dict)  # kind -> [count, total wall]
    done: int = 0
    last_print: float = 0.0

    @classmethod
    def for_tasks(cls, tasks: list, workers: int, stream=sys.stderr) -> "Progress":
        pending, prior_total = {}, {}
        for task in tasks:
            pending[task.kind] = pending.get(task.kind, 0) + 1
            prior_total[task.kind] = prior_total.get(task.kind, 0.0) + task.prior_s
        priors = {kind: prior_total[kind] / n for kind, n in pending.items()}
        return cls(pending, priors, workers, stream)

    def update(self, kind: str, wall: float) -> None:
        self.pending[kind] -= 1
        self.done += 1
        count_total = self.seen.setdefault(kind, [0, 0.0])
        count_total[0] += 1
        count_total[1] += wall
        self.show()

    def seconds_left(self) -> float:
        def mean(kind):
            if kind in self.seen:
                return self.seen[kind][1] / self.seen[kind][0]
            return self.priors[kind]
        return sum(n * mean(k) for k, n in self.pending.items()) / self.workers

    def show(self, final: bool = False) -> None:
        now = time.monotonic()
        tty = getattr(self.stream, "isatty", lambda: False)()
        # On a terminal redraw a few times a second; in a log, a line every 10 s.
        if not final and now - self.last_print < (0.2 if tty else 10.0):
            return
        self.last_print = now
        total = self.done + sum(self.pending.values())
        elapsed, left = now - self.start, self.seconds_left()
        # The bar shows the share of the estimated time: tasks differ too much to count them.
        frac = 1.0 if final or elapsed + left <= 0 else elapsed / (elapsed + left)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = (f"[{bar}] {100 * frac:3.0f}% {self.done}/{total} tasks  "
                f"elapsed {_clock(elapsed)}  left ~{_clock(left)}")
        self.stream.write(("\r" + line if tty else line + "\n") + ("\n" if tty and final else ""))
        self.stream.flush()


def _clock(seconds: float) -> str:
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


# ----------------------------------------------------------------------------
# The run


def run_pool(tasks: list, tables: dict[str, CsvTable], workers: int) -> int:
    """Run the tasks in a spawn process pool, appending each row as it finishes.

    Returns the number of rows written. ``KeyboardInterrupt`` propagates after
    the pending tasks are cancelled; every row written so far is on disk.
    """
    if not tasks:
        return 0
    progress = Progress.for_tasks(tasks, workers)
    handles = {name: table.open_append() for name, table in tables.items()}
    writers = {name: csv.writer(handle, lineterminator="\n") for name, handle in handles.items()}
    # One BLAS thread per worker: the workers already fill the cores, and
    # oversubscription would distort the measured compute times.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init)
    written = 0
    try:
        futures = {pool.submit(run_task, task): task for task in tasks}
        not_done = set(futures)
        while not_done:
            finished, not_done = wait(not_done, timeout=1.0, return_when=FIRST_COMPLETED)
            for future in finished:
                task = futures[future]
                rows, wall = future.result()
                for row in rows:
                    writers[task.table].writerow([_to_text(row.get(f)) for f in tables[task.table].fields])
                handles[task.table].flush()  # a finished case is on disk before the next
                written += len(rows)
                progress.update(task.kind, wall)
            if not finished:
                progress.show()
        progress.show(final=True)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for handle in handles.values():
            handle.close()
    return written


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    wall_start = time.monotonic()
    try:
        settings = resolve_settings(args)
        out = Path(args.out)
        prepare_folder(out, settings)
        tables = make_tables(out)
        done = {}
        for name, table in tables.items():
            done[name], dropped = table.repair()
            if dropped:
                print(f"{PROG}: dropped {dropped} torn line(s) from {table.path}", file=sys.stderr)
    except UsageError as exc:
        return fail(PROG, str(exc))
    workers = args.workers or os.cpu_count() or 1
    tasks = pending_tasks(build_tasks(settings), done)
    resumed = sum(len(keys) for keys in done.values())
    print(f"{PROG}: {len(tasks)} tasks to run on {workers} worker(s)"
          + (f", {resumed} rows already in {out}" if resumed else ""), file=sys.stderr)
    try:
        written = run_pool(tasks, tables, workers)
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; the finished rows are saved in {out}. "
              "Rerun the same command to resume.", file=sys.stderr)
        return 130
    except BrokenProcessPool:
        return fail(PROG, f"a worker process died (out of memory?); the finished rows are saved in {out}; "
                          "rerun the same command to resume", code=1)
    from mavguide.experiment.report import RunInfo, write_report  # after the pool: keeps workers light
    from mavguide.experiment.plots import write_figures

    results, convergence = tables["results"].read(), tables["convergence"].read()
    figures, figure_note = write_figures(out, settings, results, convergence)
    info = RunInfo(argv=list(sys.argv[1:] if argv is None else argv), workers=workers,
                   wall_s=time.monotonic() - wall_start, rows_now=written, rows_resumed=resumed)
    write_report(out / "report.md", settings, results, convergence, info, figures, figure_note)
    if figure_note:
        print(f"{PROG}: {figure_note}", file=sys.stderr)
    print(f"{PROG}: wrote {out / 'report.md'} ({written} new rows, {_clock(info.wall_s)} wall)", file=sys.stderr)
    return 0
