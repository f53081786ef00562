"""``report.md`` of ``mavguide experiment``: our tables beside the paper's.

Every number is computed from the rows of ``results.csv`` and
``convergence.csv`` (so a resumed run reports every case, old and new).

Conventions (also written into the report):

- compute time is the solver's own wall time (the solve alone, not the
  true-dynamics check), over every case attempted, failures included;
- errors and ``T`` are over the usable cases: Algorithm 1 when it returned a
  plan, the reference when it converged *or* kept its last iterate with the
  tolerance unmet (as the paper's bvp4c reported errors for every case);
- the optimality gap ``cost_alg1 / cost_ref - 1`` and the speed ratio
  ``t_ref / t_alg1`` are first taken on the cases where the reference
  converged, then, separately labelled, on every usable reference case.
"""
from __future__ import annotations

import math
import os
import platform
import statistics
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from mavguide.experiment.settings import (
    ALG1_VARIANTS,
    REFERENCE_SOLVERS,
    SOLVER_LABELS,
    SOLVERS,
    USABLE,
    Settings,
)
from mavguide.guidance.planning.algorithm1 import PlanOptions
from mavguide.model.perturbation import WIND_MODELS

_DEFAULT = PlanOptions()  # our default variant, described in the notes as it is

SCENARIO_TITLES = {
    "none": "No wind (paper Table 2)",
    "uni": "Unidirectional gusts (paper Table 3)",
    "any": "Random-direction gusts (paper Table 4)",
}
COMPONENTS = (("eps_rx", "eps_x (m)"), ("eps_ry", "eps_y (m)"), ("eps_rz", "eps_z (m)"),
              ("eps_vx", "eps_vx (m/s)"), ("eps_vy", "eps_vy (m/s)"), ("eps_vz", "eps_vz (m/s)"))

# The paper's Tables 2-4 as (Alg. 1 mean, bvp4c mean, Alg. 1 max, bvp4c max).
# Time and eps_x are the paper's, as read from its tables; the other rows are transcribed from
# the OCR text of the paper (seed/landing-paper.txt): "?" marks an exponent
# the OCR lost, "†" a value as printed that cannot be right (max below mean).
PAPER_TABLES = {
    "none": {
        "compute_s": ("0.1661", "0.4687", "0.6749", "1.4088"),
        "eps_rx": ("3.57e-4", "3.54e-4", "3.33e-3", "2.75e-3"),
        "eps_ry": ("3.63e-4", "3.48e-4", "2.96e-3", "2.83e-3"),
        "eps_rz": ("4.71e-4", "1.25e-3", "2.78e-3", "2.86e-3"),
        "eps_vx": ("1.27e-?", "1.87e-?", "6.63e-3", "1.64e-?"),
        "eps_vy": ("1.27e-3", "1.88e-?", "5.65e-3", "1.63e-?"),
        "eps_vz": ("2.18e-3", "6.91e-4", "1.02e-?", "1.40e-?"),
    },
    "uni": {
        "compute_s": ("0.1587", "0.9227", "0.3118", "1.6267"),
        "eps_rx": ("2.14e-1", "2.58e-1", "1.25", "2.26"),
        "eps_ry": ("1.06e-3", "1.31e-1", "1.60e-2", "2.49"),
        "eps_rz": ("1.38e-3", "2.16e-1", "1.61e-2", "3.29"),
        "eps_vx": ("1.30e-2", "1.47e-2", "9.65e-2", "1.05e-1"),
        "eps_vy": ("7.00e-3", "4.77e-3", "1.32e-3 †", "8.75e-2"),
        "eps_vz": ("7.94e-3", "1.34e-2", "6.88e-4 †", "1.19e-1"),
    },
    "any": {
        "compute_s": ("0.1291", "1.3180", "0.1803", "2.0972"),
        "eps_rx": ("3.08e-1", "4.56e-1", "2.67", "2.83"),
        "eps_ry": ("3.11e-1", "4.28e-1", "2.02", "3.18"),
        "eps_rz": ("3.13e-3", "4.44e-1", "3.13e-1", "3.04"),
        "eps_vx": ("1.87e-2", "2.37e-2", "1.06e-1", "1.29e-1"),
        "eps_vy": ("1.80e-2", "2.23e-2", "1.34e-1", "1.40e-1"),
        "eps_vz": ("1.78e-?", "2.71e-2", "1.23e-2", "1.43e-1"),
    },
}
PAPER_MEAN_T = {"none": 44.69, "uni": 44.40, "any": 44.46}


@dataclass(frozen=True)
class RunInfo:
    """Facts about this invocation for the report's header."""

    argv: list[str]
    workers: int
    wall_s: float
    rows_now: int
    rows_resumed: int


@dataclass(frozen=True)
class SolverStats:
    """Per-scenario statistics of one solver (see the module docstring)."""

    cases: int
    ok: int
    not_converged: int
    failed: int
    time_mean: float
    time_max: float
    mean: dict  # field -> mean over usable cases
    max: dict


def solver_stats(rows: list[dict]) -> SolverStats:
    """Statistics of one solver's rows of one scenario."""
    usable = [r for r in rows if r["outcome"] in USABLE]
    fields = [f for f, _ in COMPONENTS] + ["eps_r", "eps_v", "T"]
    times = [r["compute_s"] for r in rows if math.isfinite(r["compute_s"])]
    return SolverStats(
        cases=len(rows),
        ok=sum(r["outcome"] == "ok" for r in rows),
        not_converged=sum(r["outcome"] == "not_converged" for r in rows),
        failed=sum(r["outcome"] not in USABLE for r in rows),
        time_mean=_mean(times), time_max=_max(times),
        mean={f: _mean([r[f] for r in usable]) for f in fields},
        max={f: _max([r[f] for r in usable]) for f in fields},
    )


def _mean(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else math.nan


def _max(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    return float(np.max(values)) if values else math.nan


@dataclass(frozen=True)
class Comparison:
    """Optimality gap and speed ratio of an Algorithm 1 variant against the reference."""

    cases: int
    gap_mean: float
    gap_median: float
    gap_min: float
    gap_max: float
    speed_ratio: float  # mean reference time / mean Algorithm 1 time
    speed_ratio_median: float  # median of the per-case ratios


def compare(alg1: list[dict], reference: list[dict], outcomes: tuple[str, ...]) -> Comparison:
    """Pair the cases where both solvers are usable and the reference's outcome is in ``outcomes``."""
    ref_by_case = {r["case"]: r for r in reference if r["outcome"] in outcomes}
    pairs = [(a, ref_by_case[a["case"]]) for a in alg1 if a["outcome"] == "ok" and a["case"] in ref_by_case]
    pairs = [(a, r) for a, r in pairs if math.isfinite(a["cost"]) and math.isfinite(r["cost"]) and r["cost"] > 0]
    if not pairs:
        return Comparison(0, *([math.nan] * 6))
    gaps = [a["cost"] / r["cost"] - 1.0 for a, r in pairs]
    ratios = [r["compute_s"] / a["compute_s"] for a, r in pairs]
    return Comparison(
        cases=len(pairs), gap_mean=statistics.fmean(gaps), gap_median=statistics.median(gaps),
        gap_min=min(gaps), gap_max=max(gaps),
        speed_ratio=(statistics.fmean(r["compute_s"] for _, r in pairs)
                     / statistics.fmean(a["compute_s"] for a, _ in pairs)),
        speed_ratio_median=statistics.median(ratios),
    )


# ----------------------------------------------------------------------------
# Formatting


def _e(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.2e}"


def _f(x: float, digits: int = 4) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.3f} %"


def _ranges(numbers: list[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` -> ``"0-2, 5, 7-8"``."""
    numbers = sorted(numbers)
    parts, start = [], None
    for i, n in enumerate(numbers):
        start = n if start is None else start
        if i + 1 == len(numbers) or numbers[i + 1] != n + 1:
            parts.append(str(start) if start == n else f"{start}-{n}")
            start = None
    return ", ".join(parts)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


# ----------------------------------------------------------------------------
# Sections


def _integration_note(options: PlanOptions) -> str:
    """How a variant integrates the sampled forcing, for the notes."""
    if options.integration == "spectral":
        return ("spectral integration: Chebyshev-Lobatto nodes on each piece between gust switches, their "
                "count from the piece's length and a nested error estimate (M unused), integrals exact "
                "for the interpolating polynomial")
    nodes = "doubled nodes at the gust switches" if options.switch_nodes else "uniform nodes"
    return f"integration exact for a piecewise {options.integration} through the samples, {nodes}"


def machine_lines(info: RunInfo) -> list[str]:
    import scipy

    lines = [f"- CPU: {cpu_model()}, {os.cpu_count()} logical cores; {info.workers} worker process(es)",
             f"- OS: {platform.platform()}",
             f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}"
             + _matplotlib_version()]
    return lines


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _matplotlib_version() -> str:
    try:
        import matplotlib
    except ImportError:
        return ", matplotlib not installed"
    return f", matplotlib {matplotlib.__version__}"


def scenario_section(scenario: str, rows: list[dict]) -> list[str]:
    """Tables of one scenario laid out like the paper's, the paper's figures beside ours."""
    by_solver = {s: [r for r in rows if r["solver"] == s] for s in SOLVERS}
    stats = {s: solver_stats(by_solver[s]) for s in SOLVERS}
    paper = PAPER_TABLES[scenario]
    header = ["", SOLVER_LABELS["alg1-paper"], "paper Alg. 1", SOLVER_LABELS["alg1-default"],
              SOLVER_LABELS["reference"], "paper bvp4c", SOLVER_LABELS["reference-split"]]
    lines = [f"## {SCENARIO_TITLES[scenario]}", ""]
    for title, col, pick in (("Mean", 0, "mean"), ("Maximum", 2, "max")):
        def ours(field, pick=pick):
            return [_e(getattr(stats[s], pick)[field]) for s in SOLVERS]

        time_key = "time_mean" if pick == "mean" else "time_max"
        t = [_f(getattr(stats[s], time_key)) for s in SOLVERS]
        body = [["compute time (s)", t[0], paper["compute_s"][col], t[1], t[2], paper["compute_s"][col + 1], t[3]]]
        for field, label in COMPONENTS:
            o = ours(field)
            body.append([label, o[0], paper[field][col], o[1], o[2], paper[field][col + 1], o[3]])
        for field, label in (("eps_r", "&#124;eps_r&#124; (m)"), ("eps_v", "&#124;eps_v&#124; (m/s)")):
            o = ours(field)
            body.append([label, o[0], "", o[1], o[2], "", o[3]])
        if pick == "mean":
            T = [_f(stats[s].mean["T"], 2) for s in SOLVERS]
            body.append(["T (s)", T[0], f"{PAPER_MEAN_T[scenario]:.2f}", T[1], T[2], "", T[3]])
        lines += [f"**{title}**", ""] + _table(header, body) + [""]
    lines += ["Cases: " + "; ".join(
        f"{SOLVER_LABELS[s]} {st.cases} ({st.ok} " + ("converged" if s in REFERENCE_SOLVERS else "ok")
        + (f", {st.not_converged} tolerance not met" if s in REFERENCE_SOLVERS else "")
        + f", {st.failed} failed)" for s, st in stats.items()), ""]
    for solver in REFERENCE_SOLVERS:
        not_conv = [r["case"] for r in by_solver[solver] if r["outcome"] == "not_converged"]
        if not_conv:
            lines += [f"{SOLVER_LABELS[solver]}: cases with the tolerance not met (last iterate kept and "
                      f"evaluated, included above): {len(not_conv)}: {_ranges(not_conv)}.", ""]
    return lines


def gap_section(settings: Settings, results: list[dict]) -> list[str]:
    lines = ["## Beyond the paper: optimality gap and speed ratio", "",
             "Gap = Alg. 1 cost / reference cost - 1 (energy cost 1/2 &int;|a_c|^2 dt; "
             "positive: Alg. 1 spends more). Speed ratio = reference compute time / Alg. 1 compute time "
             "(ratio of the means, and median of the per-case ratios).", ""]
    header = ["scenario", "variant", "reference cases", "cases", "gap mean", "gap median", "gap min",
              "gap max", "speed ratio (means)", "speed ratio (median)"]
    body = []
    for scenario in settings.scenarios:
        for solver in REFERENCE_SOLVERS:
            ref = [r for r in results if r["scenario"] == scenario and r["solver"] == solver]
            for variant in ALG1_VARIANTS:
                alg = [r for r in results if r["scenario"] == scenario and r["solver"] == variant]
                for label, outcomes in (("converged", ("ok",)), ("all usable", USABLE)):
                    c = compare(alg, ref, outcomes)
                    body.append([scenario, SOLVER_LABELS[variant], f"{SOLVER_LABELS[solver]}, {label}",
                                 str(c.cases), _pct(c.gap_mean), _pct(c.gap_median), _pct(c.gap_min),
                                 _pct(c.gap_max), _f(c.speed_ratio, 1), _f(c.speed_ratio_median, 1)])
    lines += _table(header, body) + [
        "", "On 'all usable' the reference's iterate did not meet its tolerance on some cases: its "
        "trajectory then misses the boundary conditions by its own residual, so its cost is not a "
        "strict lower bound there. The split reference (one collocation segment per gust piece, "
        "tolerance 1e-5) meets its tolerance in gusts, so its 'converged' rows measure Algorithm 1's "
        "optimality gap.", ""]
    return lines


#: Wind-driven components whose paper means decide which wind model reproduces the paper.
DECIDING = (("uni", "eps_rx"), ("any", "eps_rx"), ("any", "eps_ry"))
#: A model reproduces the paper when each deciding ratio ours / paper is within this factor.
REPRODUCTION_FACTOR = 2.0


def paper_number(text: str) -> float:
    """A transcribed paper figure as a number; NaN when the OCR lost it ('?') or it cannot be right ('†')."""
    if "?" in text or "†" in text:
        return math.nan
    return float(text)


def _ratio(ours: float, paper: str) -> float:
    ref = paper_number(paper)
    return ours / ref if math.isfinite(ours) and math.isfinite(ref) and ref > 0 else math.nan


def _x(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.2g}x"


def wind_model_stats(results: list[dict], scenario: str) -> dict[str, SolverStats]:
    """Statistics of Algorithm 1's paper variant on ``scenario`` under each wind model present."""
    out = {}
    for model in WIND_MODELS:
        rows = [r for r in results if r["scenario"] == scenario and r["solver"] == "alg1-paper"
                and r["wind_model"] == model]
        if rows:
            out[model] = solver_stats(rows)
    return out


def reproduction_verdict(results: list[dict]) -> tuple[dict[str, list[float]], list[str]]:
    """The deciding ratios per model, and the models whose ratios are all within the factor."""
    ratios: dict[str, list[float]] = {}
    for scenario, field in DECIDING:
        for model, st in wind_model_stats(results, scenario).items():
            ratios.setdefault(model, []).append(_ratio(st.mean[field], PAPER_TABLES[scenario][field][0]))
    complete = {m: r for m, r in ratios.items() if len(r) == len(DECIDING) and all(map(math.isfinite, r))}
    good = [m for m, r in complete.items()
            if all(1.0 / REPRODUCTION_FACTOR <= x <= REPRODUCTION_FACTOR for x in r)]
    return complete, good


def wind_model_section(settings: Settings, results: list[dict]) -> list[str]:
    """The paper's Tables 3-4 (Algorithm 1) beside our paper variant under each wind model."""
    scenarios = [s for s in ("uni", "any") if s in settings.scenarios]
    if not scenarios:
        return []
    lines = ["## Which wind model the paper flew (Tables 3-4)", "",
             "The paper's Algorithm 1 (N = 50, M = 1000) beside our paper variant with the same settings, "
             "on the same cases and gusts, under each reading of Eq. 38: `push` (a force from the gust "
             "alone, added to the still-air drag) and `airspeed` (drag on v - w). Ratio = ours / paper; "
             "n/a where the paper's figure is unreadable in the OCR.", ""]
    models = [m for m in WIND_MODELS if any(r["wind_model"] == m for r in results)]
    for scenario in scenarios:
        stats = wind_model_stats(results, scenario)
        paper = PAPER_TABLES[scenario]
        header = ["", "paper mean"] + [f"{m} {q}" for m in models for q in ("mean", "ratio")] + \
                 ["paper max"] + [f"{m} {q}" for m in models for q in ("max", "ratio")]
        body = []
        for field, label in COMPONENTS:
            row = [label, paper[field][0]]
            for m in models:
                value = stats[m].mean[field] if m in stats else math.nan
                row += [_e(value), _x(_ratio(value, paper[field][0]))]
            row.append(paper[field][2])
            for m in models:
                value = stats[m].max[field] if m in stats else math.nan
                row += [_e(value), _x(_ratio(value, paper[field][2]))]
            body.append(row)
        cases = ", ".join(f"{m} {stats[m].ok} of {stats[m].cases}" for m in models if m in stats)
        lines += [f"**{SCENARIO_TITLES[scenario]}** (plans: {cases})", ""] + _table(header, body) + [""]
    ratios, good = reproduction_verdict(results)
    deciding = ", ".join(f"{f} of {s}" for s, f in DECIDING)
    summary = "; ".join(f"{m}: " + ", ".join(_x(x) for x in r) for m, r in ratios.items())
    if not ratios:
        verdict = "No verdict: the run lacks one of the gusty scenarios."
    elif good:
        verdict = (f"**Verdict: {' and '.join(good)} reproduces the paper**: the mean {deciding} are within a "
                   f"factor {REPRODUCTION_FACTOR:g} of the paper's ({summary}).")
    else:
        verdict = (f"**Verdict: neither model is within a factor {REPRODUCTION_FACTOR:g} of the paper** on the "
                   f"mean {deciding} ({summary}).")
    lines += [verdict, "", f"The tables above this section are of the `{settings.wind_model}` model.", ""]
    return lines


def failures_section(results: list[dict]) -> list[str]:
    failed = [r for r in results if r["outcome"] not in USABLE]
    lines = ["## Failures (no usable solution)", ""]
    if not failed:
        return lines + ["None: every solver returned a usable solution on every case.", ""]
    body = [[r["scenario"], str(r["case"]), r["solver"], r["wind_model"], str(r["status"]),
             r["message"].replace("|", "/")]
            for r in sorted(failed, key=lambda r: (r["scenario"], r["solver"], r["wind_model"], r["case"]))]
    return lines + _table(["scenario", "case", "solver", "wind model", "status", "message"], body) + [""]


def convergence_section(settings: Settings, rows: list[dict]) -> list[str]:
    lines = ["## Convergence (paper Figs. 2-3)", "",
             f"{settings.convergence_runs} random cases per point (initial conditions of Eq. 41, "
             f"'{settings.convergence_scenario}' gusts); mean |eps_r| and |eps_v| over the cases where "
             "Algorithm 1 returned a plan. Our default variant stops early at its tolerance, so its N "
             "is an upper bound on the iterations.", ""]
    for sweep, fixed, values in (("N", f"M = {settings.sweep_M}", settings.n_values),
                                 ("M", f"N = {settings.sweep_N}", settings.m_values)):
        body = []
        for value in values:
            cells = [str(value)]
            for variant in ALG1_VARIANTS:
                pts = [r for r in rows if r["sweep"] == sweep and r["variant"] == variant and r[sweep] == value]
                ok = [r for r in pts if r["outcome"] in USABLE]
                cells += [_e(_mean([r["eps_r"] for r in ok])), _e(_mean([r["eps_v"] for r in ok])),
                          f"{len(pts) - len(ok)}/{len(pts)}"]
            body.append(cells)
        header = [sweep] + [f"{SOLVER_LABELS[v]} {q}" for v in ALG1_VARIANTS
                            for q in ("mean eps_r (m)", "mean eps_v (m/s)", "failed")]
        lines += [f"**Against {sweep} ({fixed})**", ""] + _table(header, body) + [""]
    return lines


def notes_lines(settings: Settings, info: RunInfo) -> list[str]:
    return [
        "## Notes", "",
        f"- Compute time is each solver's own wall time for the solve alone, measured while "
        f"{info.workers} worker process(es) ran in parallel on this machine (one BLAS thread each); "
        "it is taken over every case attempted; the workers compete for the memory system, so for "
        "timings free of that contention rerun with --workers 1 (the errors do not change). "
        "The paper's times are MATLAB on the authors' machine.",
        "- Errors (Eq. 33): the plan's control flown in the true dynamics (DOP853, rtol 1e-12, restarted "
        "at every gust switch), |r(T) - r_f| and |v(T) - v_f| and their absolute components; means and "
        "maxima over the usable cases. The reference's usable cases include those where solve_bvp kept "
        "its last iterate with the tolerance unmet, as the paper's bvp4c reported errors for every case.",
        f"- Algorithm 1 for the tables: N = {settings.table_N}, M = {settings.table_M}. Paper variant: "
        f"fixed N, uniform nodes, trapezoidal rule. Our default: stops at a relative change of "
        f"{_DEFAULT.tol:g}, {_integration_note(_DEFAULT)}.",
        "- Reference: scipy.integrate.solve_bvp on the full nonlinear TPBVP (tol 1e-3, max 1000 nodes), "
        "our counterpart of bvp4c, with the paper's initial guess.",
        "- Paper figures: compute time and eps_x as read from the paper's tables; the other components "
        "transcribed from the paper's OCR text: '?' marks an exponent the OCR lost, '†' a value as "
        "printed that cannot be right (its maximum is below its mean).",
        "- Every number here is recomputed from results.csv and convergence.csv (one row per case and "
        "solver) in this folder.",
        "",
    ]


def write_report(path: Path, settings: Settings, results: list[dict], convergence: list[dict],
                 info: RunInfo, figures: list[tuple[str, str]], figure_note: str | None) -> None:
    """Write ``report.md``."""
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# mavguide experiment: the paper's Section 5, reproduced", "",
             f"Generated {now} by `mavguide experiment {' '.join(info.argv)}`.", "",
             "## Machine, versions, settings", ""]
    lines += machine_lines(info)
    lines += [f"- Seed {settings.seed}; {settings.runs} cases per scenario; scenarios "
              f"{', '.join(settings.scenarios)}; wind model `{settings.wind_model}` (Algorithm 1 also under "
              f"{', '.join(settings.other_wind_models) or 'no other'}); convergence study "
              + (f"{settings.convergence_runs} cases per point, N in {list(settings.n_values)} "
                 f"(M = {settings.sweep_M}), M in {list(settings.m_values)} (N = {settings.sweep_N})"
                 if settings.convergence else "skipped"),
              f"- Wall time of this invocation: {info.wall_s:.1f} s ({info.rows_now} rows computed now, "
              f"{info.rows_resumed} resumed from earlier runs); all settings in settings.json", ""]
    if settings.convergence:
        lines += convergence_section(settings, convergence)
    main = [r for r in results if r["wind_model"] == settings.wind_model]
    for scenario in settings.scenarios:
        lines += scenario_section(scenario, [r for r in main if r["scenario"] == scenario])
    lines += wind_model_section(settings, results)
    lines += gap_section(settings, main)
    lines += failures_section(results)
    lines += ["## Figures", ""]
    lines += [f"![{caption}]({name})" for name, caption in figures] or [figure_note or "No figures."]
    lines += [""] + notes_lines(settings, info)
    path.write_text("\n".join(lines))
