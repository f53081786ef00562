"""Landings of the guidance node on a real PX4 SITL (SIH quadrotor), judged by SIH's ground truth.

Needs a PX4 SIH build in $PX4_SIH_DIR (docs/px4.md). Each landing starts a fresh px4 (on a
free instance) standing on the pad: the node climbs to a random start point (30-60 m
up, 10-40 m off the pad in each horizontal axis), plans from its hover there and lands
on the pad; PX4's land detector and auto-disarm end each flight. The
touchdown is judged on HIL_STATE_QUATERNION (port 19410 + instance): distance from the
pad, vertical and horizontal speed at contact. ``--plant`` flies the same starts on
plant_sim with the same quadrotor profile (lockstep), judged by its own touchdown report.

    PX4_SIH_DIR=... .venv/bin/python tools/bench_px4.py --runs 20 --speeds 5 1 --plant
"""
from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mavguide import launcher
from mavguide.launcher import child_env, free_udp_port, mavguide_command
from plant_sim import px4_sih

MAVGUIDE = [sys.executable, "-m", "mavguide"]
TARGET_DISTANCE, TARGET_VZ = 0.5, 0.7


def starts(runs: int, seed: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        x, y = (rng.uniform(10.0, 40.0) * rng.choice([-1.0, 1.0]) for _ in range(2))
        out.append((round(float(x), 1), round(float(y), 1), round(float(rng.uniform(30.0, 60.0)), 1)))
    return out


def node(port: int, start, *extra: str, timeout: float = 600.0) -> tuple[int, dict, str]:
    cmd = [*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--profile", "sih_quad", "--json",
           "--no-telemetry", *extra]
    if start is not None:
        cmd += ["--start", *(f"{c:g}" for c in start)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=child_env(), timeout=timeout)
    lines = proc.stdout.strip().splitlines()
    return proc.returncode, (json.loads(lines[-1]) if lines else {}), proc.stderr


def px4_run(speed: float, start, logs: Path | None, k: int) -> tuple[int, dict, str, dict, float]:
    """One landing on a fresh px4: (exit code, summary, node stderr, ground-truth touchdown, wall s)."""
    instance = px4_sih.free_instance(avoid=(6, 7))
    truth = px4_sih.GroundTruth(19410 + instance)
    try:
        with px4_sih.Px4Sih(instance, speed=speed) as px4:
            t0 = time.monotonic()
            code, summary, err = node(px4.offboard_port, start)
            wall = time.monotonic() - t0
            time.sleep(0.2)
            if logs is not None:
                (logs / f"px4x{speed:g}_{k}.node.log").write_text(err)
                (logs / f"px4x{speed:g}_{k}.px4.log").write_text(px4.log_text())
    finally:
        truth.close()
    tds = truth.touchdowns()
    return code, summary, err, (tds[0] if tds else {}), wall


def px4_runs(speed: float, points, logs: Path | None) -> list[dict]:
    rows = []
    for k, start in enumerate(points):
        code, summary, err, td, wall = px4_run(speed, start, logs, k)
        rows.append({"vehicle": f"px4 x{speed:g}", "run": k, "start": start, "exit": code, "wall_s": wall,
                     "distance": td.get("distance"), "vz": td.get("vertical_speed"),
                     "vh": td.get("horizontal_speed"), "node_distance": summary.get("touchdown_distance"),
                     "node_vz": summary.get("touchdown_vertical_speed"),
                     "rtt_ms": 1e3 * (summary.get("timesync_rtt_s") or float("nan")),
                     "plans": summary.get("plans"), "failsafe": summary.get("failsafe"),
                     "rate_timesync": summary.get("timesync_clock_rate"),
                     "rate_states": summary.get("state_clock_rate"),
                     "offboard_loss": code == 5, "disarmed": summary.get("vehicle_disarmed"),
                     "terminal_distance": summary.get("terminal_distance"),
                     "terminal_speed": summary.get("terminal_speed"), "hold_s": summary.get("descent_hold_s"),
                     "error": summary.get("error", "")})
        print(_row(rows[-1]), flush=True)
    return rows


def plant_runs(points) -> list[dict]:
    rows = []
    for k, start in enumerate(points):
        port = free_udp_port()
        plant = launcher.start(mavguide_command("plant-sim", "--lockstep", "--exit-on-touchdown",
                                                "--profile", "sih_quad",
                                                "--r0", *(f"{c:g}" for c in start), "--v0", "0", "0", "0",
                                                "--offboard", f"127.0.0.1:{port}",
                                                "--gcs", f"127.0.0.1:{free_udp_port()}"))
        try:
            code, summary, _ = node(port, None, "--vehicle-type", "plant_sim")
        finally:
            launcher.stop(plant)
        report = summary.get("vehicle_report", {})
        rows.append({"vehicle": "plant_sim", "run": k, "start": start, "exit": code, "wall_s": None,
                     "distance": report.get("td_rh"), "vz": abs(report.get("td_vz", float("nan"))),
                     "vh": report.get("td_vh"), "node_distance": summary.get("touchdown_distance"),
                     "node_vz": summary.get("touchdown_vertical_speed"), "rtt_ms": None, "plans": summary.get("plans"),
                     "failsafe": summary.get("failsafe"), "rate_timesync": None, "rate_states": None,
                     "offboard_loss": False, "disarmed": None, "terminal_distance": None,
                     "terminal_speed": None, "hold_s": None, "error": summary.get("error", "")})
        print(_row(rows[-1]), flush=True)
    return rows


def _f(x, spec=".3f") -> str:
    return "-" if x is None else format(x, spec)


def _row(r: dict) -> str:
    return (f"{r['vehicle']:<10} {r['run']:>3} start {str(r['start']):<22} exit {r['exit']} "
            f"dist {_f(r['distance'])} m  vz {_f(r['vz'])}  vh {_f(r['vh'])} m/s  "
            f"(node: {_f(r['node_distance'])} m, {_f(r['node_vz'])} m/s)  rtt {_f(r['rtt_ms'], '.1f')} ms  "
            f"plans {r['plans']}  clock x{_f(r['rate_timesync'], '.2f')} (states x{_f(r['rate_states'], '.2f')})  "
            f"at 2 m: {_f(r['terminal_distance'], '.2f')} m off, {_f(r['terminal_speed'], '.2f')} m/s, "
            f"held {_f(r['hold_s'], '.1f')} s  failsafe {r['failsafe'] or r['offboard_loss']}  {r['error'][:80]}")


def summarise(rows: list[dict]) -> None:
    print("\nvehicle     runs  within 0.5 m & vz<=0.7  dist median/max (m)  vz median/max  vh median/max  "
          "rtt median/max (ms)  plans median/max  clock rate: timesync / states (median)  failsafes  exit!=0  "
          "at terminal height: off pad median/max (m)  speed median/max  hold median/max (s)")
    for vehicle in dict.fromkeys(r["vehicle"] for r in rows):
        sel = [r for r in rows if r["vehicle"] == vehicle]
        ok = [r for r in sel if r["distance"] is not None and r["distance"] <= TARGET_DISTANCE
              and r["vz"] is not None and r["vz"] <= TARGET_VZ]

        def stat(key, sel=sel):
            xs = [r[key] for r in sel if r[key] is not None and r[key] == r[key]]
            return (f"{statistics.median(xs):.3f} / {max(xs):.3f}") if xs else "-"

        def median(key, sel=sel):
            xs = [r[key] for r in sel if r[key] is not None]
            return f"{statistics.median(xs):.2f}" if xs else "-"

        print(f"{vehicle:<11} {len(sel):>4}  {len(ok):>3} of {len(sel):<19} {stat('distance'):<20} {stat('vz'):<14} "
              f"{stat('vh'):<14} {stat('rtt_ms'):<19} {stat('plans'):<17} "
              f"{median('rate_timesync') + ' / ' + median('rate_states'):<39} "
              f"{sum(bool(r['failsafe']) or r['offboard_loss'] for r in sel):<10} "
              f"{sum(r['exit'] != 0 for r in sel):<8} "
              f"{stat('terminal_distance'):<20} {stat('terminal_speed'):<14} {stat('hold_s')}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--speeds", type=float, nargs="*", default=[5.0, 1.0],
                   help="PX4_SIM_SPEED_FACTORs to fly (none: plant_sim only)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--plant", action="store_true", help="also fly the same starts on plant_sim")
    p.add_argument("--json", help="write every run's figures to this file")
    p.add_argument("--logs", type=Path, help="write each run's node and px4 log to this folder")
    args = p.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # stop px4 on the way out
    reason = px4_sih.skip_reason()
    if reason:
        print(f"bench_px4: {reason}", file=sys.stderr)
        return 2
    points = starts(args.runs, args.seed)
    if args.logs is not None:
        args.logs.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    for speed in args.speeds:
        rows += px4_runs(speed, points, args.logs)
    if args.plant:
        rows += plant_runs(points)
    summarise(rows)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
