"""``report.md`` of a campaign, and its PNG figures (histograms of the errors, the landing points)."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavguide.campaign.task import FAILED, LANDED, NOT_LANDED

__all__ = ["PERCENTILES", "QUANTITIES", "ReportInfo", "percentiles", "write_figures", "write_report"]

PERCENTILES = (50.0, 95.0, 99.0)
#: (row field, label, unit) of the percentile table.
QUANTITIES = (
    ("eps_r", "touchdown position error eps_r", "m"),
    ("eps_v", "touchdown velocity error eps_v", "m/s"),
    ("t", "touchdown time", "s"),
    ("energy", "energy (thrust delivered)", "m^2/s^3"),
    ("plans", "plans per landing", ""),
    ("plan_median_s", "plan compute, median of a landing", "s"),
    ("plan_max_s", "plan compute, max of a landing", "s"),
    ("wall_s", "wall time of a run (node process)", "s"),
    ("flight_wall_s", "wall time of the flight alone", "s"),
)
MAX_LISTED = 200  # failures listed in the report (all are in results.csv)


@dataclass(frozen=True)
class ReportInfo:
    command: Sequence[str]
    where: str  # the cluster that ran this call
    workers: int
    runs_now: int
    wall_s: float


def percentiles(values: Sequence[float]) -> tuple[float, ...]:
    """p50, p95, p99 and max of the finite values (NaN when there are none)."""
    a = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return (math.nan,) * (len(PERCENTILES) + 1)
    return (*(float(np.percentile(a, p)) for p in PERCENTILES), float(a.max()))


def write_report(path: Path, settings: dict[str, Any], rows: list[dict[str, Any]], info: ReportInfo,
                 figures: Sequence[str], figure_note: str | None) -> None:
    counts = {status: sum(r["status"] == status for r in rows) for status in (LANDED, NOT_LANDED, FAILED)}
    lines = ["# Campaign report", "",
             f"Command: `mavguide campaign {' '.join(info.command)}`", "",
             f"- seed {settings['seed']}, {len(rows)} runs in the folder: " + ", ".join(
                 f"{n} {status}" for status, n in counts.items()),
             f"- this call: {info.runs_now} runs on {info.where} ({info.workers} worker(s)), "
             f"{info.wall_s:.1f} s wall" + (f", {60.0 * info.runs_now / info.wall_s:.1f} landings per minute"
                                          if info.runs_now and info.wall_s > 0 else ""),
             "- dispersions: `" + _compact(settings["dispersions"]) + "`", "",
             "## Touchdown and guidance (runs that touched down)", "",
             "| quantity | n | p50 | p95 | p99 | max |", "|---|---|---|---|---|---|"]
    touched = [r for r in rows if r["status"] != FAILED]
    for name, label, unit in QUANTITIES:
        values = [r[name] for r in touched if r.get(name) is not None]
        cells = " | ".join(f"{v:.4g}" for v in percentiles(values))
        n = sum(1 for v in values if math.isfinite(v))
        lines.append(f"| {label}{f' ({unit})' if unit else ''} | {n} | {cells} |")
    bad = [r for r in rows if r["status"] != LANDED]
    lines += ["", f"## Not landed and failed runs ({len(bad)})", ""]
    if not bad:
        lines.append("None.")
    lines += [f"- run {r['run']}: {r['status']}: {r['message'] or 'no message'}" for r in bad[:MAX_LISTED]]
    if len(bad) > MAX_LISTED:
        lines.append(f"- ... and {len(bad) - MAX_LISTED} more (results.csv has them all)")
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in figures] or [figure_note or "None."]
    lines += ["", "Each run's inputs, touchdown line, node summary and messages are in `runs/NNNNNN/`; "
              "`mavguide campaign --out DIR --rerun K` flies run K again from them.", ""]
    path.write_text("\n".join(lines))


def _compact(value: Any) -> str:
    import json

    return json.dumps(value, separators=(",", ":"))


def write_figures(out: Path, rows: list[dict[str, Any]]) -> tuple[list[str], str | None]:
    """``hist_eps_r.png``, ``hist_eps_v.png``, ``landing.png``; ``(names, None)`` or ``([], why not)``."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return [], "figures skipped: matplotlib is not installed (pip install 'mavguide[plot]')"
    touched = [r for r in rows if r["status"] != FAILED and math.isfinite(r.get("eps_r", math.nan))]
    if not touched:
        return [], "figures skipped: no run touched down"
    names = []
    for name, label in (("eps_r", "touchdown position error eps_r (m)"),
                        ("eps_v", "touchdown velocity error eps_v (m/s)")):
        values = np.array([r[name] for r in touched])
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.hist(values, bins=min(50, max(5, len(values) // 5)))
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        p50, p95, p99, _ = percentiles(values.tolist())
        ax.set_title(f"{len(values)} landings: p50 {p50:.3g}, p95 {p95:.3g}, p99 {p99:.3g}")
        fig.tight_layout()
        fig.savefig(out / f"hist_{name}.png", dpi=100)
        plt.close(fig)
        names.append(f"hist_{name}.png")
    fig, ax = plt.subplots(figsize=(5, 5))
    for status, colour in ((LANDED, "tab:blue"), (NOT_LANDED, "tab:red")):
        pts = [(r["land_x"], r["land_y"]) for r in touched if r["status"] == status]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.scatter(xs, ys, s=8, c=colour, label=f"{status} ({len(pts)})")
    ax.plot([0.0], [0.0], "k+", markersize=12, label="target")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title("touchdown points")
    fig.tight_layout()
    fig.savefig(out / "landing.png", dpi=100)
    plt.close(fig)
    names.append("landing.png")
    return names, None
