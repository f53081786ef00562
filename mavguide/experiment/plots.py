"""PNG figures of ``mavguide experiment`` (matplotlib, an optional extra).

- ``convergence_N.png``, ``convergence_M.png``: mean eps_r and eps_v against N
  and M (paper Figs. 2-3), log scales, both Algorithm 1 variants;
- ``hist_<scenario>.png``: histograms of |eps_r| and |eps_v| per solver with
  log-spaced bins (paper Figs. 5-8, 10-11);
- ``landing_<scenario>.png``: landing points on the X-Y plane, one panel per
  solver, each on its own scale (paper Figs. 9 and 12).

matplotlib is imported lazily and used through its object API (no pyplot
state); without it the figures are skipped with a message.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mavguide.experiment.settings import ALG1_VARIANTS, SOLVER_LABELS, SOLVERS, USABLE, Settings

COLORS = {"alg1-paper": "tab:blue", "alg1-default": "tab:green", "reference": "tab:orange",
          "reference-split": "tab:red"}
SCENARIO_NAMES = {"none": "no wind", "uni": "unidirectional gusts", "any": "random-direction gusts"}
DPI = 120


def write_figures(out: Path, settings: Settings, results: list[dict],
                  convergence: list[dict]) -> tuple[list[tuple[str, str]], str | None]:
    """Write the PNGs; return ``[(file name, caption)]`` and a note if skipped."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return [], "matplotlib is not installed: figures skipped (pip install 'mavguide[plot]')"
    figures = []
    for sweep in ("N", "M") if settings.convergence else ():
        if any(r["sweep"] == sweep for r in convergence):  # none yet: a stopped run, or its tasks lost
            figures.append(_convergence(Figure, out, settings, convergence, sweep))
    for scenario in settings.scenarios:
        rows = [r for r in results if r["scenario"] == scenario and r["outcome"] in USABLE]
        figures.append(_histograms(Figure, out, scenario, rows))
        figures.append(_landing(Figure, out, scenario, rows))
    return figures, None


def _save(fig, out: Path, name: str, caption: str) -> tuple[str, str]:
    fig.savefig(out / name, dpi=DPI)
    return name, caption


def _convergence(Figure, out, settings: Settings, rows, sweep: str):
    fixed = f"M = {settings.sweep_M}" if sweep == "N" else f"N = {settings.sweep_N}"
    values = settings.n_values if sweep == "N" else settings.m_values
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, field, unit in zip(axes, ("eps_r", "eps_v"), ("m", "m/s"), strict=True):
        for variant in ALG1_VARIANTS:
            means = []
            for value in values:
                vals = [r[field] for r in rows if r["sweep"] == sweep and r["variant"] == variant
                        and r[sweep] == value and r["outcome"] in USABLE and math.isfinite(r[field])]
                means.append(np.mean(vals) if vals else np.nan)
            ax.plot(values, means, "o-", color=COLORS[variant], label=SOLVER_LABELS[variant])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(sweep)
        ax.set_ylabel(f"mean |{field}| ({unit})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"Algorithm 1: mean landing error against {sweep} ({fixed}, "
                 f"{settings.convergence_runs} cases per point, {settings.convergence_scenario} gusts)")
    return _save(fig, out, f"convergence_{sweep}.png", f"Mean error against {sweep} ({fixed})")


def _log_bins(values: list[float], count: int = 40) -> np.ndarray:
    """Log-spaced bin edges covering the positive finite values."""
    vals = np.array([v for v in values if math.isfinite(v) and v > 0.0])
    if vals.size == 0:
        return np.logspace(-6, 0, count + 1)
    lo, hi = np.log10(vals.min()), np.log10(vals.max())
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    return np.logspace(lo, hi, count + 1)


def _histograms(Figure, out, scenario: str, rows):
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, field, unit in zip(axes, ("eps_r", "eps_v"), ("m", "m/s"), strict=True):
        bins = _log_bins([r[field] for r in rows])
        for solver in SOLVERS:
            vals = [r[field] for r in rows if r["solver"] == solver and math.isfinite(r[field]) and r[field] > 0]
            if vals:
                ax.hist(vals, bins=bins, histtype="step", linewidth=1.6, color=COLORS[solver],
                        label=f"{SOLVER_LABELS[solver]} (median {np.median(vals):.2g})")
        ax.set_xscale("log")
        ax.set_xlabel(f"|{field}| ({unit})")
        ax.set_ylabel("cases")
        ax.grid(True, which="both", alpha=0.3)
        # Above the bars, so it never hides the distribution.
        ax.legend(fontsize="small", loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False)
    fig.suptitle(f"Distribution of the landing errors, {SCENARIO_NAMES[scenario]}")
    return _save(fig, out, f"hist_{scenario}.png", f"Error distributions, {SCENARIO_NAMES[scenario]}")


def _landing(Figure, out, scenario: str, rows):
    fig = Figure(figsize=(13, 4.4), layout="constrained")
    axes = fig.subplots(1, len(SOLVERS))
    for ax, solver in zip(axes, SOLVERS, strict=True):
        pts = np.array([(r["land_x"], r["land_y"]) for r in rows if r["solver"] == solver], dtype=float)
        pts = pts[np.all(np.isfinite(pts), axis=1)] if pts.size else pts.reshape(0, 2)
        ax.scatter(pts[:, 0], pts[:, 1], s=8, alpha=0.6, color=COLORS[solver])
        ax.plot([0], [0], "k+", markersize=12, label="target")
        if len(pts):
            mean = pts.mean(axis=0)
            ax.plot(*mean, "rx", markersize=10, label=f"mean ({mean[0]:.2g}, {mean[1]:.2g}) m")
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        ax.set_title(SOLVER_LABELS[solver])
        ax.set_xlabel("x (m, east)")
        ax.set_ylabel("y (m, north)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", loc="best")
    fig.suptitle(f"Landing points on the X-Y plane, {SCENARIO_NAMES[scenario]} (each panel on its own scale)")
    return _save(fig, out, f"landing_{scenario}.png", f"Landing points, {SCENARIO_NAMES[scenario]}")
