"""Random cases of ``mavguide experiment`` and the tasks that solve them.

The tasks run in the worker processes: each returns the rows it computed.
Case ``k`` of a random stream draws from ``default_rng([seed, stream, k])``, so
neither a resume nor the number of workers changes any number.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mavguide.defaults import (
    GUST_SCENARIOS,
    PAPER_R0_HIGH,
    PAPER_R0_LOW,
    PAPER_V0_HIGH,
    PAPER_V0_LOW,
    TARGET_POSITION,
    TARGET_VELOCITY,
    WIND_MODEL,
)
from mavguide.experiment.settings import ALG1_VARIANTS, CONVERGENCE_STREAM, SOLVERS, Settings
from mavguide.guidance.planning.algorithm1 import PlanOptions, plan_landing
from mavguide.guidance.planning.batch import plan_landings
from mavguide.model.gusts import generate_gusts
from mavguide.model.physics import Environment
from mavguide.reference.bvp import solve_reference, solve_reference_split
from mavguide.truth.evaluate import errors_at_end, evaluate_control, evaluate_plan, simulate

# Target and initial-condition box of the paper (Eq. 41).
R_F = np.array(TARGET_POSITION)
V_F = np.array(TARGET_VELOCITY)
R0_LOW, R0_HIGH = np.array(PAPER_R0_LOW), np.array(PAPER_R0_HIGH)
V0_LOW, V0_HIGH = np.array(PAPER_V0_LOW), np.array(PAPER_V0_HIGH)

#: Algorithm 1 cases planned together by one task (one compiled plan_landings call): few
#: enough that the tasks spread over the workers and an interruption loses little.
BATCH_CASES = 25



def alg1_options(variant: str, N: int, M: int) -> PlanOptions:
    """Algorithm 1 options of a variant: the paper's plain one or our default."""
    return PlanOptions.paper(N=N, M=M) if variant == "alg1-paper" else PlanOptions(N=N, M=M)

@dataclass(frozen=True)
class Case:
    """One random landing: initial state and gust profile."""

    r0: np.ndarray
    v0: np.ndarray
    env: Environment


def draw_case(seed: int, stream: int, k: int, scenario: str, wind_model: str = WIND_MODEL) -> Case:
    """Case ``k`` of a random stream, reproducible on its own (Eq. 41 box).

    The wind model draws nothing: a case is the same landing and gusts under every model.
    """
    rng = np.random.default_rng([seed, stream, k])
    r0 = rng.uniform(R0_LOW, R0_HIGH)
    v0 = rng.uniform(V0_LOW, V0_HIGH)
    return Case(r0, v0, Environment(gusts=generate_gusts(scenario, rng=rng), wind_model=wind_model))


def _case_row(scenario: str, k: int, solver: str, wind_model: str, case: Case) -> dict:
    """The columns of a results row that say which case it is and where it starts."""
    row = {"scenario": scenario, "case": k, "solver": solver, "wind_model": wind_model}
    row.update(zip(("x0", "y0", "z0"), case.r0, strict=True))
    row.update(zip(("vx0", "vy0", "vz0"), case.v0, strict=True))
    return row


@dataclass(frozen=True)
class CaseTask:
    """One solver on one case of a scenario: one row of ``results.csv``."""

    seed: int
    scenario: str
    case: int
    solver: str
    N: int
    M: int
    wind_model: str = WIND_MODEL
    table: str = field(default="results", init=False)

    @property
    def kind(self) -> str:
        return f"{self.solver}/{'calm' if self.scenario == 'none' else 'gusts'}"

    @property
    def prior_s(self) -> float:
        """Rough wall time before any is measured (for the first time-left estimate)."""
        if self.solver == "reference":
            return 0.1 if self.scenario == "none" else 2.0
        if self.solver == "reference-split":
            return 0.3 if self.scenario == "none" else 3.5
        return 0.03

    def keys(self) -> list[tuple[str, ...]]:
        return [(self.scenario, str(self.case), self.solver, self.wind_model)]

    def run(self) -> list[dict]:
        case = draw_case(self.seed, GUST_SCENARIOS.index(self.scenario), self.case, self.scenario, self.wind_model)
        row = _case_row(self.scenario, self.case, self.solver, self.wind_model, case)
        try:
            row.update(self._solve(case))
        except Exception as exc:  # noqa: BLE001 - a crash is a listed failure, not a lost case
            row.update(status=-1, outcome="failed", message=f"{type(exc).__name__}: {exc}")
        return [row]

    def _solve(self, case: Case) -> dict:
        if self.solver == "reference":
            return _solve_reference(case, solve_reference)
        if self.solver == "reference-split":
            return _solve_reference(case, solve_reference_split)
        options = alg1_options(self.solver, self.N, self.M)
        plan = plan_landing(case.r0, case.v0, R_F, V_F, case.env, options)
        out = {"status": plan.status, "message": plan.message, "T": plan.T, "cost": plan.cost,
               "compute_s": plan.compute_s, "iterations": plan.iterations}
        if not plan.success:
            return out | {"outcome": "failed"}
        return out | {"outcome": "ok"} | _error_fields(evaluate_plan(plan, R_F, V_F, case.env))


@dataclass(frozen=True)
class BatchTask:
    """Algorithm 1 on several cases of a scenario in one compiled call: one row of
    ``results.csv`` per case, the same rows as one :class:`CaseTask` per case.

    ``compute_s`` of a row is the case's own solve inside the call plus its share of
    the call's overhead (:class:`~mavguide.guidance.planning.batch.LandingPlans`).
    """

    seed: int
    scenario: str
    cases: tuple[int, ...]
    solver: str
    N: int
    M: int
    wind_model: str = WIND_MODEL
    table: str = field(default="results", init=False)

    @property
    def kind(self) -> str:
        return f"{self.solver}/{'calm' if self.scenario == 'none' else 'gusts'}"

    @property
    def prior_s(self) -> float:
        return 0.03 * len(self.cases)

    def keys(self) -> list[tuple[str, ...]]:
        return [(self.scenario, str(k), self.solver, self.wind_model) for k in self.cases]

    def run(self) -> list[dict]:
        stream = GUST_SCENARIOS.index(self.scenario)
        drawn = [draw_case(self.seed, stream, k, self.scenario, self.wind_model) for k in self.cases]
        rows = [_case_row(self.scenario, k, self.solver, self.wind_model, case)
                for k, case in zip(self.cases, drawn, strict=True)]
        try:
            plans = plan_landings([c.r0 for c in drawn], [c.v0 for c in drawn], R_F, V_F, [c.env for c in drawn],
                                  alg1_options(self.solver, self.N, self.M))
        except Exception as exc:  # noqa: BLE001 - a crash is a listed failure, not a lost case
            for row in rows:
                row.update(status=-1, outcome="failed", message=f"{type(exc).__name__}: {exc}")
            return rows
        for j, (row, case) in enumerate(zip(rows, drawn, strict=True)):
            row.update(status=int(plans.status[j]), message=plans.messages[j], T=float(plans.T[j]),
                       cost=float(plans.cost[j]), compute_s=float(plans.compute_s[j]),
                       iterations=int(plans.iterations[j]))
            if not plans.success[j]:
                row["outcome"] = "failed"
                continue
            try:
                ev = evaluate_control(plans.T[j], plans.a0[j], plans.a1[j], case.r0, case.v0, R_F, V_F, case.env)
            except Exception as exc:  # noqa: BLE001
                row.update(status=-1, outcome="failed", message=f"{type(exc).__name__}: {exc}")
                continue
            row.update({"outcome": "ok"} | _error_fields(ev))
        return rows


def _solve_reference(case: Case, solver) -> dict:
    sol = solver(case.r0, case.v0, R_F, V_F, case.env)
    out = {"status": sol.status, "message": sol.message, "compute_s": sol.compute_s, "nodes": sol.nodes}
    if not sol.usable:
        return out | {"outcome": "failed"}
    y_T, _ = simulate(sol.control, sol.T, case.r0, case.v0, case.env)
    out |= {"T": sol.T, "cost": sol.cost, "outcome": "ok" if sol.success else "not_converged"}
    return out | _error_fields(errors_at_end(y_T, R_F, V_F))


def _error_fields(ev) -> dict:
    out = {"eps_r": ev.eps_r, "eps_v": ev.eps_v, "land_x": ev.r_T[0], "land_y": ev.r_T[1]}
    out.update(zip(("eps_rx", "eps_ry", "eps_rz"), ev.eps_r_xyz, strict=True))
    out.update(zip(("eps_vx", "eps_vy", "eps_vz"), ev.eps_v_xyz, strict=True))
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
    wind_model: str = WIND_MODEL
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
        case = draw_case(self.seed, CONVERGENCE_STREAM, self.case, self.scenario, self.wind_model)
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


Task = CaseTask | BatchTask | SweepTask


def run_task(task: Task) -> tuple[list[dict], float]:
    """Worker entry point: the task's rows and its wall time (for the time estimate)."""
    start = time.perf_counter()
    rows = task.run()
    return rows, time.perf_counter() - start


def compile_kernels() -> None:
    """Compile Algorithm 1's numba kernels once, in this process, before the workers start.

    numba's kernels freshly compiled in a process and those loaded from its
    on-disk cache differ in the last bits (numba 0.68, fastmath kernels), and
    Algorithm 1 amplifies that to ~1e-8 relative in the landing errors. With
    the cache written here first, every worker loads the same machine code, so
    a resumed row repeats the row it replaces bit for bit.
    """
    case = draw_case(0, CONVERGENCE_STREAM, 0, "any")
    for variant in ALG1_VARIANTS:
        plan_landing(case.r0, case.v0, R_F, V_F, case.env, alg1_options(variant, 3, 100))
        plan_landings([case.r0], [case.v0], R_F, V_F, [case.env], alg1_options(variant, 3, 100))


def build_tasks(settings: Settings, solvers: tuple[str, ...] = SOLVERS) -> list[Task]:
    """The tasks of ``solvers`` in a run, the slowest kinds first (better load balance).

    The convergence sweeps are those of the Algorithm 1 variants among ``solvers``.
    """
    tasks: list[Task] = []
    scenarios = sorted(settings.scenarios, key=lambda s: s == "none")
    variants = [v for v in ALG1_VARIANTS if v in solvers]
    for reference in (s for s in ("reference-split", "reference") if s in solvers):
        for scenario in scenarios:
            tasks += [CaseTask(settings.seed, scenario, k, reference, settings.table_N, settings.table_M,
                               settings.wind_model) for k in range(settings.runs)]
    for solver in variants:
        for scenario in scenarios:
            tasks += _batches(settings, scenario, solver, settings.wind_model)
    # Algorithm 1 under the other wind models (cheap): the report's wind-model comparison.
    for model in settings.other_wind_models:
        for solver in variants:
            for scenario in scenarios:
                if scenario != "none":
                    tasks += _batches(settings, scenario, solver, model)
    if settings.convergence:
        sweeps = {"M": tuple((settings.sweep_N, M) for M in settings.m_values),
                  "N": tuple((N, settings.sweep_M) for N in settings.n_values)}
        for sweep, points in sweeps.items():
            for variant in variants:
                tasks += [SweepTask(settings.seed, sweep, variant, k, points, settings.convergence_scenario,
                                    settings.wind_model) for k in range(settings.convergence_runs)]
    return tasks


def _batches(settings: Settings, scenario: str, solver: str, wind_model: str) -> list[BatchTask]:
    """The cases of a scenario in :data:`BATCH_CASES`-sized Algorithm 1 tasks."""
    return [BatchTask(settings.seed, scenario, tuple(range(k, min(k + BATCH_CASES, settings.runs))), solver,
                      settings.table_N, settings.table_M, wind_model) for k in range(0, settings.runs, BATCH_CASES)]


def pending_tasks(tasks: list[Task], done: dict[str, set]) -> list[Task]:
    """The tasks (or the points of sweep tasks) whose rows are not in the CSVs yet."""
    out: list[Task] = []
    for task in tasks:
        seen = done[task.table]
        if isinstance(task, SweepTask):
            points = tuple(p for p, key in zip(task.points, task.keys(), strict=True) if key not in seen)
            if points:
                out.append(SweepTask(task.seed, task.sweep, task.variant, task.case, points, task.scenario,
                                     task.wind_model))
        elif isinstance(task, BatchTask):
            cases = tuple(k for k, key in zip(task.cases, task.keys(), strict=True) if key not in seen)
            if cases:
                out.append(BatchTask(task.seed, task.scenario, cases, task.solver, task.N, task.M, task.wind_model))
        elif task.keys()[0] not in seen:
            out.append(task)
    return out
