"""Landings of the guidance node on a real PX4 SITL (SIH quadrotor), judged by SIH's ground truth.

Needs a PX4 SIH build in $PX4_SIH_DIR (docs/px4.md). Each landing starts a fresh px4 (on a
free instance) standing on the pad: the node climbs to a random start point (30-60 m
up, 10-40 m off the pad in each horizontal axis), plans from its hover there and lands
on the pad; PX4's land detector and auto-disarm end each flight. The
touchdown is judged on HIL_STATE_QUATERNION (port 19410 + instance): distance from the
pad, vertical and horizontal speed at contact. ``--plant`` flies the same starts on
plant_sim with the same quadrotor profile (lockstep), judged by its own touchdown report.
``--px4-land`` flies the same starts with PX4's own modes (take-off, reposition to the start, RTL:
back over the pad and down on it), judged by the same truth: what PX4 itself makes of its estimate.
For each flight the estimate's own error is printed too: where PX4's estimate put the vehicle at
the contact (the node's touchdown witness) against where SIH's truth has it.

    PX4_SIH_DIR=... .venv/bin/python tools/bench_px4.py --runs 20 --speeds 5 1 --plant --px4-land
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import socket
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


def _estimate_error(estimate_enu, td: dict) -> float | None:
    """Horizontal distance between PX4's estimate at the contact (ENU from the pad) and the truth's."""
    if estimate_enu is None or "north" not in td:
        return None
    return math.hypot(estimate_enu[0] - td["east"], estimate_enu[1] - td["north"])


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
    td = dict(tds[0]) if tds else {}
    td["estimate_error"] = _estimate_error(summary.get("touchdown_offset_enu"), td)
    return code, summary, err, td, wall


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
                     "estimate_error": td.get("estimate_error"), "error": summary.get("error", "")})
        print(_row(rows[-1]), flush=True)
    return rows


class _Px4Link:
    """PX4's offboard link for flying it with its own modes (COMMAND_LONG / COMMAND_INT)."""

    def __init__(self, port: int):
        from mavguide.mavlink.dialect import mavlink

        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.peer, self.sysid = None, 0
        self.last: dict = {}  # message type -> the newest
        self.positions: list[tuple[float, float, float]] = []  # (monotonic s, east, north) of PX4's estimate

    def pump(self, seconds: float = 0.05) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and self.peer is None:
                    self.peer, self.sysid = addr, msg.get_srcSystem()
                self.last[msg.get_type()] = msg
                if msg.get_type() == "LOCAL_POSITION_NED":
                    self.positions.append((time.monotonic(), msg.y, msg.x))

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.sysid, 1, cmd, 0, *p))

    def reposition(self, lat: float, lon: float, alt: float) -> None:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT: the position in degE7, not float32 degrees)."""
        self.send(self.mav.command_int_encode(self.sysid, 1, 0, 192, 0, 0, -1.0, 1.0, 0.0, float("nan"),
                                              round(lat * 1e7), round(lon * 1e7), alt))

    def wait(self, ok, seconds: float, what: str) -> None:
        deadline = time.monotonic() + seconds
        while not ok():
            if time.monotonic() > deadline:
                raise RuntimeError(f"PX4's own landing: {what} not within {seconds:g} s")
            self.pump()

    def close(self) -> None:
        self.sock.close()


def _fly_px4_landing(link: _Px4Link, start, speed: float) -> None:
    """Take off, reposition to ``start`` (ENU from the pad), RTL (PX4's own way back to home and down on
    it, RTL_RETURN_ALT 60 m and RTL_DESCEND_ALT 30 m by default), auto-disarm."""
    link.wait(lambda: "GLOBAL_POSITION_INT" in link.last and link.peer is not None, 30.0, "a position")
    home = link.last["GLOBAL_POSITION_INT"]
    lat0, lon0, alt0 = home.lat * 1e-7, home.lon * 1e-7, home.alt * 1e-3
    k = math.degrees(1.0 / 6_371_000.0)

    def here(east: float, north: float) -> tuple[float, float]:
        return lat0 + north * k, lon0 + east * k / math.cos(math.radians(lat0))

    def at(east: float, north: float, up: float) -> bool:
        p = link.last.get("LOCAL_POSITION_NED")
        return p is not None and math.hypot(p.x - north, p.y - east) < 1.0 and abs(-p.z - up) < 1.0 \
            and math.hypot(p.vx, p.vy) < 0.3

    wall = 120.0 / min(speed, 3.0)
    link.command(400, 1.0)  # arm
    link.command(22, 0.0, 0.0, 0.0, float("nan"), lat0, lon0, alt0 + start[2])  # NAV_TAKEOFF
    link.wait(lambda: -getattr(link.last.get("LOCAL_POSITION_NED"), "z", 0.0) > start[2] - 1.0, wall, "the take-off")
    link.reposition(*here(start[0], start[1]), alt0 + start[2])
    link.wait(lambda: at(start[0], start[1], start[2]), wall, "the hover at the start")
    link.command(20)  # NAV_RETURN_TO_LAUNCH: back over home (the pad), down on it, disarmed
    link.wait(lambda: not (link.last["HEARTBEAT"].base_mode & 128), 2 * wall, "the auto-disarm")


def px4_own_runs(speed: float, points) -> list[dict]:
    rows = []
    for k, start in enumerate(points):
        instance = px4_sih.free_instance(avoid=(6, 7))
        truth, error = px4_sih.GroundTruth(19410 + instance), ""
        try:
            with px4_sih.Px4Sih(instance, speed=speed) as px4:
                link = _Px4Link(px4.offboard_port)
                try:
                    _fly_px4_landing(link, start, speed)
                    link.pump(0.5)
                except RuntimeError as exc:
                    error = str(exc)
                link.close()
        finally:
            truth.close()
        tds = truth.touchdowns()
        td = tds[0] if tds else {}
        estimate = None
        if td and link.positions:  # PX4's estimate when the truth touched down
            _, east, north = min(link.positions, key=lambda p: abs(p[0] - td["t"]))
            estimate = (east, north)
        rows.append({"vehicle": f"px4 own x{speed:g}", "run": k, "start": start, "exit": 1 if error else 0,
                     "wall_s": None, "distance": td.get("distance"), "vz": td.get("vertical_speed"),
                     "vh": td.get("horizontal_speed"),
                     "node_distance": None if estimate is None else math.hypot(*estimate),
                     "node_vz": None, "rtt_ms": None, "plans": None, "failsafe": None, "rate_timesync": None,
                     "rate_states": None, "offboard_loss": False, "disarmed": not error, "terminal_distance": None,
                     "terminal_speed": None, "hold_s": None, "estimate_error": _estimate_error(estimate, td),
                     "error": error})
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
                     "terminal_speed": None, "hold_s": None, "estimate_error": None,
                     "error": summary.get("error", "")})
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
            f"held {_f(r['hold_s'], '.1f')} s  estimate off {_f(r['estimate_error'], '.2f')} m  "
            f"failsafe {r['failsafe'] or r['offboard_loss']}  {r['error'][:80]}")


def summarise(rows: list[dict]) -> None:
    print("\nvehicle     runs  within 0.5 m & vz<=0.7  dist median/max (m)  vz median/max  vh median/max  "
          "rtt median/max (ms)  plans median/max  clock rate: timesync / states (median)  failsafes  exit!=0  "
          "at terminal height: off pad median/max (m)  speed median/max  hold median/max (s)  "
          "estimate's error at contact median/max (m)")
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
              f"{stat('terminal_distance'):<20} {stat('terminal_speed'):<14} {stat('hold_s'):<20} "
              f"{stat('estimate_error')}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--speeds", type=float, nargs="*", default=[5.0, 1.0],
                   help="PX4_SIM_SPEED_FACTORs to fly (none: plant_sim only)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--plant", action="store_true", help="also fly the same starts on plant_sim")
    p.add_argument("--px4-land", action="store_true",
                   help="also fly the same starts with PX4's own modes (take-off, reposition, RTL)")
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
        if args.px4_land:
            rows += px4_own_runs(speed, points)
    if args.plant:
        rows += plant_runs(points)
    summarise(rows)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
