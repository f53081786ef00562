"""PNG plots of one SITL landing, from the logger's ``telemetry.jsonl``.

matplotlib is the optional ``plot`` extra: :func:`plot_run` returns the files
written, or raises ``ImportError`` with a clear message when it is missing.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def read_topics(jsonl: Path, vehicle: str) -> dict[str, list[dict]]:
    """Decoded payloads of ``mavguide/<vehicle>/<topic>`` by topic, in arrival order.

    Lines that do not parse (a torn last line of a killed logger) are skipped.
    """
    topics: dict[str, list[dict]] = {}
    prefix = f"mavguide/{vehicle}/"
    with open(jsonl, encoding="utf-8") as lines:
        for line in lines:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            key = record.get("key", "")
            payload = record.get("payload")
            if key.startswith(prefix) and isinstance(payload, dict):
                topics.setdefault(key[len(prefix):], []).append(payload)
    return topics


def _series(records: list[dict], *names: str) -> list[np.ndarray]:
    rows = [r for r in records if all(r.get(n) is not None for n in names)]
    return [np.array([r[n] for r in rows], dtype=float) for n in names]


def plot_run(jsonl: Path, vehicle: str, out_dir: Path) -> list[Path]:
    """Write the landing's plots into ``out_dir``; returns their paths."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ImportError("plots need matplotlib: pip install 'mavguide[plot]'") from exc
    topics = read_topics(jsonl, vehicle)
    # States carry the vehicle's clock (time_boot_ms); the node's setpoints answer
    # them one for one and carry the scenario time too: that maps one to the other.
    setpoints = [p for p in topics.get("setpoint", []) if p.get("scenario_t") is not None]
    scenario = {p["t"]: p["scenario_t"] for p in setpoints}
    flown = [dict(s, scenario_t=scenario[s["t"]]) for s in topics.get("state", []) if s.get("t") in scenario]
    t, r, v = _series(flown, "scenario_t", "pos_enu", "vel_enu")
    ts, a_c = _series(setpoints, "scenario_t", "a_c_enu")
    tp, T_final, compute = _series([p for p in topics.get("plan", []) if p.get("success")],
                                   "scenario_t", "T_final", "compute_s")
    written = []
    if t.size:
        written.append(_altitude_speed(plt, t, r, v, out_dir / "altitude_speed.png"))
        written.append(_trajectory(plt, r, out_dir / "trajectory.png"))
    if ts.size:
        written.append(_control(plt, ts, a_c, out_dir / "control.png"))
    if tp.size:
        written.append(_replans(plt, tp, T_final, compute, out_dir / "replans.png"))
    return written


def _altitude_speed(plt, t, r, v, path: Path) -> Path:
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax1.plot(t, r[:, 2] / 1000.0)
    ax1.set_ylabel("altitude (km)")
    ax1.grid(True, alpha=0.3)
    ax2.plot(t, np.linalg.norm(v, axis=1), label="|v|")
    ax2.plot(t, -v[:, 2], label="descent rate -v_z")
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel("scenario time (s)")
    ax2.legend()
    ax2.grid(True, alpha=0.3)
    fig.suptitle("Altitude and speed")
    return _save(fig, path)


def _trajectory(plt, r, path: Path) -> Path:
    fig = plt.figure(figsize=(11, 5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.plot(r[:, 0], r[:, 1], r[:, 2] / 1000.0)
    ax3.scatter([0], [0], [0], color="red", label="pad")
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("altitude (km)")
    ax3.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(r[:, 0], r[:, 1])
    ax2.scatter([r[0, 0]], [r[0, 1]], label="start")
    ax2.scatter([0], [0], color="red", marker="x", label="pad")
    ax2.set_xlabel("east (m)")
    ax2.set_ylabel("north (m)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.legend()
    ax2.grid(True, alpha=0.3)
    fig.suptitle("Trajectory (ENU, pad at the origin)")
    return _save(fig, path)


def _control(plt, t, a_c, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate("xyz"):
        ax.plot(t, a_c[:, i], label=f"a_c {name}")
    ax.plot(t, np.linalg.norm(a_c, axis=1), "k--", label="|a_c|")
    ax.set_xlabel("scenario time (s)")
    ax.set_ylabel("control acceleration (m/s^2)")
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_title("Control acceleration (ENU, thrust specific force)")
    return _save(fig, path)


def _replans(plt, t, T_final, compute, path: Path) -> Path:
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax1.plot(t, T_final, ".", markersize=3)
    ax1.set_ylabel("planned touchdown time (s)")
    ax1.grid(True, alpha=0.3)
    ax2.semilogy(t, compute * 1e3, ".", markersize=3)
    ax2.set_ylabel("plan compute (ms)")
    ax2.set_xlabel("scenario time of the replan (s)")
    ax2.grid(True, alpha=0.3)
    fig.suptitle("Replans")
    return _save(fig, path)


def plot_distribution(eps_r, eps_v, path: Path) -> Path:
    """Histograms of touchdown errors over several landings (``demo --runs``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, values, label in ((axes[0], eps_r, "eps_r (m)"), (axes[1], eps_v, "eps_v (m/s)")):
        values = np.asarray(values, dtype=float)
        positive = values[values > 0]
        bins = np.logspace(np.log10(positive.min()) - 0.1, np.log10(positive.max()) + 0.1, 20) if positive.size else 10
        ax.hist(values, bins=bins)
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("landings")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Touchdown errors over {len(eps_r)} landings")
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
