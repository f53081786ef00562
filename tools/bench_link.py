#!/usr/bin/env python3
"""Benchmark: closed-loop landings in real time through a faulty link.

Each landing runs a real plant (``plant-sim --speedup K``, real-time, not lockstep),
a real guidance node, and between them the :class:`mavguide.link_proxy.FaultyLink`
proxy (in this process). Conditions are given in sim time; a sim-time delay D at
speed-up K is a wall delay D/K. The initial state is the plant's default and
there is no wind, so across seeds only the link's random choices (and the
machine's timing) vary. Prints one line per landing, then a table per
condition: the touchdown errors eps_r and eps_v (median and max), the touchdown
speeds (vertical and horizontal), the node's exit codes and verdicts, with medians.

    python tools/bench_link.py [--runs 3] [--conditions perfect,loss5] [--speedup 5]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide import launcher  # noqa: E402
from mavguide.launcher import child_env, free_udp_port  # noqa: E402
from mavguide.link_proxy import FaultyLink, Impairments  # noqa: E402

# The node's MAVLink endpoint flag, newest name first (it was renamed from --connect).
NODE_ENDPOINT_FLAGS = ("--mavlink", "--connect")
NODE = [sys.executable, "-m", "mavguide", "node"]
PLANT = [sys.executable, "-m", "mavguide", "plant-sim"]
VERDICTS = {0: "landed", 1: "not-landed", 2: "bad-usage", 3: "refused", 4: "silent", 5: "failsafe",
            6: "no-plan", 7: "crashed", 8: "aborted", None: "timeout"}


@dataclass(frozen=True)
class Condition:
    """A link condition in sim time (ms of sim time; converted at a given speed-up)."""

    name: str
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = 40.0
    blackouts: tuple[tuple[float, float], ...] = ()  # (wall s since the proxy started, sim s)

    def impairments(self, speedup: float) -> Impairments:
        return Impairments(loss=self.loss, duplicate=self.duplicate, delay_ms=self.delay_ms / speedup,
                           jitter_ms=self.jitter_ms / speedup, reorder=self.reorder,
                           reorder_ms=self.reorder_ms / speedup,
                           blackouts=tuple((start, duration / speedup) for start, duration in self.blackouts))


CONDITIONS = {c.name: c for c in (
    Condition("perfect"),
    Condition("delay20", delay_ms=20.0),
    Condition("delay100", delay_ms=100.0),
    Condition("loss5", loss=0.05),
    Condition("reorder", reorder=0.1),
    Condition("delay100+loss5+reorder", delay_ms=100.0, loss=0.05, reorder=0.1),
    # Not in the default grid:
    Condition("jitter", delay_ms=20.0, jitter_ms=40.0),
    Condition("dup10", duplicate=0.1),
    Condition("blackout", blackouts=((6.0, 1.0),)),  # starts ~mid-flight at speed-up 5
)}
DEFAULT_GRID = ("perfect", "delay20", "delay100", "loss5", "reorder", "delay100+loss5+reorder")


@dataclass
class Landing:
    condition: str
    seed: int
    exit_code: int | None
    verdict: str
    error: str = ""
    touchdown: dict | None = None  # the plant's stdout event (touchdown or lost)
    wall: float = 0.0
    link: dict = field(default_factory=dict)

    @property
    def touched_down(self) -> bool:
        return self.touchdown is not None and self.touchdown.get("event") == "touchdown"

    @property
    def proxy_lag_ms(self) -> float:
        """The instrument's worst error in this landing: wait before read or send after due."""
        return max((d.get(k, 0.0) for d in self.link.values() for k in ("max_lag_ms", "max_late_ms")), default=0.0)

    @property
    def eps_r(self) -> float:
        return self.touchdown["eps_r"] if self.touched_down else math.nan

    @property
    def eps_v(self) -> float:
        return self.touchdown["eps_v"] if self.touched_down else math.nan

    @property
    def v_down(self) -> float:
        return -self.touchdown["v_enu"][2] if self.touched_down else math.nan

    @property
    def v_horizontal(self) -> float:
        return math.hypot(*self.touchdown["v_enu"][:2]) if self.touched_down else math.nan


def node_endpoint_flag() -> str:
    """Which of NODE_ENDPOINT_FLAGS ``mavguide node --help`` offers."""
    text = subprocess.run([*NODE, "--help"], capture_output=True, text=True, env=child_env(), timeout=60).stdout
    for flag in NODE_ENDPOINT_FLAGS:
        if f"{flag} " in text or f"{flag}=" in text:
            return flag
    raise SystemExit(f"bench_link: mavguide node offers none of {', '.join(NODE_ENDPOINT_FLAGS)}")


def fly(cond: Condition, seed: int, speedup: float, endpoint_flag: str, timeout: float) -> Landing:
    """One real-time landing through the proxy."""
    node_port, vehicle_port, gcs_port = free_udp_port(), free_udp_port(), free_udp_port()
    imp = cond.impairments(speedup)
    link = FaultyLink(("127.0.0.1", node_port), up=imp, down=imp, seed=seed, vehicle_side=("127.0.0.1", vehicle_port))
    node_cmd = [*NODE, endpoint_flag, f"udpin:127.0.0.1:{node_port}", "--json", "--quiet", "--no-telemetry"]
    plant_cmd = [*PLANT, "--speedup", str(speedup), "--exit-on-touchdown",
                 "--offboard", f"127.0.0.1:{vehicle_port}", "--gcs", f"127.0.0.1:{gcs_port}"]
    start = time.monotonic()
    with link:
        node = launcher.start(node_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        plant = launcher.start(plant_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            node_out, node_err, code = _wait(node, timeout)
            # After an abort the vehicle flies on (failsafe); give it the rest of the time to come down.
            plant_out, plant_err, _ = _wait(plant, max(timeout - (time.monotonic() - start), 2.0))
        finally:
            launcher.stop(node, plant)
        stats = link.stats()
    return Landing(cond.name, seed, code, VERDICTS.get(code, f"exit {code}"), error=_error_line(node_out, node_err),
                   touchdown=_last_json(plant_out) or _lost(plant_err), wall=time.monotonic() - start,
                   link={d: vars(c) for d, c in stats.items()})


def _lost(plant_err: str) -> dict | None:
    """The plant logs a lost vehicle on stderr only (stdout has touchdowns)."""
    for line in plant_err.splitlines():
        if "vehicle lost:" in line:
            return {"event": "lost", "reason": line.split("vehicle lost:", 1)[1].strip()}
    return None


def _wait(proc: subprocess.Popen, timeout: float) -> tuple[str, str, int | None]:
    try:
        out, err = proc.communicate(timeout=timeout)
        return out, err or "", proc.returncode
    except subprocess.TimeoutExpired:
        launcher.stop(proc)
        out, err = proc.communicate()
        return out or "", err or "", None



def _last_json(text: str) -> dict | None:
    for line in reversed((text or "").strip().splitlines()):
        try:
            return json.loads(line)
        except ValueError:
            continue
    return None


def _error_line(out: str, err: str) -> str:
    summary = _last_json(out) or {}
    if summary.get("error"):
        return summary["error"]
    lines = [line for line in (err or "").splitlines() if "error" in line]
    return lines[-1] if lines else ""


# ---------------------------------------------------------------------- report
def _fmt(x: float, spec: str = ".3g") -> str:
    return "-" if x is None or math.isnan(x) else format(x, spec)


def _median(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return statistics.median(values) if values else math.nan


def progress_line(k: int, run: Landing) -> str:
    down, up = run.link.get("down", {}), run.link.get("up", {})
    td = run.touchdown or {}
    outcome = "touchdown" if run.touched_down else (f"lost: {td.get('reason')}" if td else "no touchdown")
    return (f"{k:>3} {run.condition:<24} seed {run.seed:<3} exit {str(run.exit_code):>4} {run.verdict:<10} "
            f"eps_r {_fmt(run.eps_r):>8} m  eps_v {_fmt(run.eps_v):>8} m/s  "
            f"v_down {_fmt(run.v_down):>8} v_h {_fmt(run.v_horizontal):>8} m/s  "
            f"{outcome:<12} wall {run.wall:5.1f} s  delivered/received down {down.get('delivered', 0)}/"
            f"{down.get('received', 0)} up {up.get('delivered', 0)}/{up.get('received', 0)}  proxy error max "
            f"{run.proxy_lag_ms:.1f} ms"
            + (f"  [{run.error}]" if run.error else ""))


def table(runs: list[Landing], names: list[str], max_error_ms: float) -> list[str]:
    head = (f"{'condition':<24} {'runs':>4} {'landed':>6} {'td':>3} {'lost':>4} {'stalled':>7} "
            f"{'eps_r med m':>11} {'eps_r max m':>11} {'eps_v med':>9} {'eps_v max':>9} "
            f"{'v_down med':>10} {'v_h med':>9} {'exit codes':<14} verdicts")
    lines = [head, "-" * len(head)]
    for name in names:
        rs = [r for r in runs if r.condition == name]
        if not rs:
            continue
        eps = [r.eps_r for r in rs if not math.isnan(r.eps_r)]
        eps_v = [r.eps_v for r in rs if not math.isnan(r.eps_v)]
        verdicts = Counter(r.verdict for r in rs)
        lost = sum(r.touchdown is not None and r.touchdown.get("event") == "lost" for r in rs)
        lines.append(f"{name:<24} {len(rs):>4} {sum(r.exit_code == 0 for r in rs):>6} "
                     f"{sum(r.touched_down for r in rs):>3} {lost:>4} "
                     f"{sum(r.proxy_lag_ms > max_error_ms for r in rs):>7} "
                     f"{_fmt(_median(r.eps_r for r in rs)):>11} {_fmt(max(eps) if eps else math.nan):>11} "
                     f"{_fmt(_median(eps_v)):>9} {_fmt(max(eps_v) if eps_v else math.nan):>9} "
                     f"{_fmt(_median(r.v_down for r in rs)):>10} {_fmt(_median(r.v_horizontal for r in rs)):>9} "
                     f"{','.join(str(r.exit_code) for r in rs):<14} "
                     + ", ".join(f"{v} x{n}" for v, n in verdicts.most_common()))
    return lines


# ---------------------------------------------------------------------- main
def conditions_type(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONDITIONS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"unknown condition(s) {', '.join(unknown) or text!r}; "
                                         f"known: {', '.join(CONDITIONS)}")
    return names


def positive(kind):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
        return value
    return parse


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive(int), default=3, help="landings (seeds) per condition (default 3)")
    parser.add_argument("--seed", type=int, default=1, help="first link seed (default 1)")
    parser.add_argument("--conditions", type=conditions_type, default=list(DEFAULT_GRID),
                        help=f"comma-separated, of: {', '.join(CONDITIONS)} (default: {','.join(DEFAULT_GRID)})")
    parser.add_argument("--speedup", type=positive(float), default=5.0, help="plant real-time speed-up (default 5)")
    parser.add_argument("--timeout", type=positive(float), default=90.0, help="wall s per landing (default 90)")
    parser.add_argument("--max-error-ms", type=positive(float), default=10.0,
                        help="proxy lateness (wall ms) above which a landing counts as stalled (default 10)")
    args = parser.parse_args(argv)
    flag = node_endpoint_flag()
    print(f"speed-up {args.speedup:g}, node endpoint flag {flag}; sim-time delays are wall delays / {args.speedup:g}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs "
          "(real time: a busy machine fails landings too)",
          flush=True)
    runs = []
    for name in args.conditions:
        for k in range(args.runs):
            run = fly(CONDITIONS[name], args.seed + k, args.speedup, flag, args.timeout)
            runs.append(run)
            print(progress_line(len(runs), run), flush=True)
    print()
    print("\n".join(table(runs, args.conditions, args.max_error_ms)))
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    print("landed: node exit 0; td: the plant touched down (at any speed); lost: it left its model range")
    print("eps_r, eps_v: touchdown position error |r - r_f| (m) and velocity error |v - v_f| (m/s); "
          "v_down, v_h: touchdown descent and horizontal speed (m/s); '-': no touchdown")
    print(f"stalled: landings in which the proxy itself was late by more than {args.max_error_ms:g} ms wall "
          "(a datagram waited before it was read, or was sent after due): the machine, not the link, "
          "degraded those")
    return 0


if __name__ == "__main__":
    sys.exit(main())
