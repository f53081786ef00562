#!/usr/bin/env python3
"""Benchmark: closed-loop SITL landings in lockstep (plant_sim + mavguide node).

Each run starts a real plant process and a real guidance node (UDP on
loopback, lockstep), with a random initial state in the paper's ranges and
random-direction gusts that the guidance does not know, on a vehicle profile
(``--profile``: ideal, realistic, harsh or a JSON file; docs/plant_sim.md). It
prints, per run and in summary: touchdown eps_r and eps_v (from the plant, on the
true state; mean, p95, max), the node's energy against the open-loop Algorithm 1
plan that knows the gusts and the vehicle's true mass and drag (the paper's setting,
with everything known), counted on the thrust the engine delivered; the steps flown with a clipped
command, failures (the node's exit code not 0, or no touchdown), and the wall time
(whole node process, and the flight alone).

    python tools/bench_sitl.py [--runs 20] [--seed 1] [--wind any] [--wind-model airspeed] [--profile realistic]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide.campaign.landing import fly  # noqa: E402
from mavguide.defaults import WIND_MODEL  # noqa: E402
from mavguide.guidance.planning.algorithm1 import plan_landing  # noqa: E402
from mavguide.model.gusts import GustProfile  # noqa: E402
from mavguide.model.perturbation import WIND_MODELS  # noqa: E402
from mavguide.model.physics import Environment  # noqa: E402
from mavguide.model.vehicle import FALCON9  # noqa: E402
from plant_sim.profile import PRESETS, profile_from_dict  # noqa: E402

RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def fly_once(r0, v0, wind: str, seed: int, workdir: Path, telemetry: bool, timeout: float = 120.0,
             wind_model: str = WIND_MODEL, profile: str = "ideal", node_args: tuple[str, ...] = (),
             node_profile: str | None = None) -> dict:
    """One lockstep landing; returns the plant's touchdown event, the node's summary and exit code."""
    flight = fly(r0, v0, workdir, wind=wind, seed=seed, wind_model=wind_model, profile=profile,
                 node_profile=node_profile, node_args=node_args, telemetry=telemetry, timeout=timeout)
    if flight.node_code != 0:
        print(f"    node exited {flight.node_code}: {flight.node_stderr.strip()[-200:]}", flush=True)
    return {"touchdown": flight.touchdown, "summary": flight.summary, "wall": flight.wall_s,
            "gusts": GustProfile.from_dict(flight.wind), "code": flight.node_code, "timings": flight.timings}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--wind", choices=("none", "uni", "any"), default="any")
    parser.add_argument("--telemetry", action="store_true", help="let the node publish on Zenoh (default off)")
    parser.add_argument("--wind-model", choices=tuple(WIND_MODELS), default=WIND_MODEL,
                        help="how the gusts enter the drag, for the plant (the truth), the node and the oracle plan")
    parser.add_argument("--profile", default="ideal", help="vehicle profile: ideal, realistic, harsh or a JSON file")
    parser.add_argument("--node-profile", default=None,
                        help="the profile the node is told (default: the vehicle's; 'ideal' flies blind)")
    parser.add_argument("--node-arg", action="append", default=[], metavar="ARG",
                        help="extra argument for the node, e.g. --node-arg=--observer-gain=0.1 (repeatable)")
    args = parser.parse_args(argv)
    rows, failures, splits = [], [], []
    profile = PRESETS.get(args.profile) or profile_from_dict(json.loads(Path(args.profile).read_text()))
    true_vehicle = profile.true_vehicle(FALCON9)  # the oracle knows the vehicle's errors too
    print(f"{'run':>3} {'eps_r m':>10} {'eps_v m/s':>10} {'T s':>7} {'energy/oracle-1':>16} "
          f"{'plans':>6} {'plan ms med/max':>16} {'wall s':>7} {'flight s':>9} {'sat':>5} {'exit':>4}")
    with tempfile.TemporaryDirectory(prefix="bench_sitl_") as tmp:
        for k in range(args.runs):
            rng = np.random.default_rng([args.seed, k])
            r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000]).round(3)
            v0 = rng.uniform([-100, -100, -500], [100, 100, -300]).round(3)
            out = fly_once(r0, v0, args.wind, args.seed * 1000 + k, Path(tmp), args.telemetry,
                           wind_model=args.wind_model, profile=args.profile, node_args=tuple(args.node_arg),
                           node_profile=args.node_profile)
            td, sm = out["touchdown"], out["summary"]
            if out["code"] != 0:
                failures.append((k, out["code"], td.get("event")))
            if td.get("event") != "touchdown" or "energy" not in sm:
                print(f"{k:>3} no touchdown ({td.get('event')}), node exit {out['code']}", flush=True)
                continue
            oracle = plan_landing(r0, v0, RF, VF, Environment(vehicle=true_vehicle, gusts=out["gusts"],
                                                              wind_model=args.wind_model))
            # the thrust the engine delivered (the plant's account when it models an engine), not the commands
            energy = td.get("thrust_energy") or sm["energy"]
            row = (td["eps_r"], td["eps_v"], td["t"], energy / oracle.cost - 1.0,
                   sm["plans"], sm["plan_compute_median_s"], sm["plan_compute_max_s"], out["wall"], sm["wall_flight_s"],
                   td.get("saturated_steps", 0), sm.get("bounded_plans", 0), sm.get("infeasible_plans", 0))
            rows.append(row)
            splits.append(split(out["timings"], td["t"], sm["setpoints_sent"], out["wall"]))
            print(f"{k:>3} {row[0]:>10.3e} {row[1]:>10.3e} {row[2]:>7.2f} {row[3]:>+16.2e} {row[4]:>6d} "
                  f"{row[5] * 1e3:>7.2f}/{row[6] * 1e3:<8.2f} {row[7]:>7.2f} {row[8]:>9.2f} {row[9]:>5d} "
                  f"{out['code']:>4d}", flush=True)
    print()
    print(f"runs: {args.runs}  touchdowns: {len(rows)}  profile: {args.profile}  wind: {args.wind} "
          f"(unknown to the guidance), wind model {args.wind_model}")
    print(f"failures (node exit != 0 or no touchdown): {len(failures)}"
          + "".join(f"  run {k}: exit {code} ({event})" for k, code, event in failures))
    if not rows:
        return 1
    a = np.array(rows)

    def spread(column) -> str:
        return f"mean {column.mean():.3e}  p95 {np.percentile(column, 95):.3e}  max {column.max():.3e}"

    print(f"touchdown eps_r  {spread(a[:, 0])} m    "
          "(targets: ideal mean <= 1e-2; realistic mean <= 0.1, p95 <= 0.25)")
    print(f"touchdown eps_v  {spread(a[:, 1])} m/s  (targets: ideal mean <= 2e-2; realistic mean <= 0.1)")
    print(f"energy vs oracle open-loop plan: mean {a[:, 3].mean():+.2e}  max |.| {np.abs(a[:, 3]).max():.2e}  "
          f"(target within 1e-3)")
    sat = a[:, 9]
    print(f"saturated steps: {int((sat > 0).sum())} of {len(rows)} landings clipped, mean {sat.mean():.1f}, "
          f"max {int(sat.max())}")
    print(f"plans outside the thrust bounds: {int((a[:, 10] > 0).sum())} landings flew a bounded final time "
          f"(plans {int(a[:, 10].sum())}), {int((a[:, 11] > 0).sum())} met an infeasible plan "
          f"(plans {int(a[:, 11].sum())})")
    print(f"plan compute: median {statistics.median(a[:, 5]) * 1e3:.2f} ms, max {a[:, 6].max() * 1e3:.2f} ms")
    per_45 = a[:, 7] / a[:, 2] * 45.0
    print(f"wall per landing: median {statistics.median(a[:, 7]):.2f} s "
          f"(flight alone {statistics.median(a[:, 8]):.2f} s); "
          f"scaled to a 45 s landing: median {statistics.median(per_45):.2f} s, max {per_45.max():.2f} s "
          "(target < 5 s)")
    print_split(splits)
    return 1 if failures else 0


def split(timings: dict, sim_t: float, steps: int, wall: float) -> dict:
    """Where one landing's wall time went (s), per step (ms), and its ratio to real time."""
    flight = timings.get("flight_s", float("nan"))
    return {"start": timings.get("node_start_s", float("nan")), "handshake": timings.get("handshake_s", float("nan")),
            "flight": flight, "exit": timings.get("exit_s", float("nan")), "plant stop": timings.get("stop_s"),
            "flight ms/step": 1e3 * flight / steps,
            "node cpu ms/step": 1e3 * timings.get("node_cpu_s", float("nan")) / steps,
            "plant cpu ms/step": 1e3 * timings.get("plant_cpu_s", float("nan")) / steps,
            "x real time (flight)": sim_t / flight, "x real time (wall)": sim_t / wall, "wall": wall}


def print_split(splits: list[dict]) -> None:
    """The median split of the landings' wall time: start (node process start to its link bound:
    interpreter and imports), handshake (to offboard, kernels loaded), flight (to the verdict),
    exit (the process's end); the CPU per step of each process (start included) and the ratio to real time."""
    if not splits:
        return
    med = {key: statistics.median(s[key] for s in splits) for key in splits[0]}
    print(f"wall split (median): start {med['start']:.3f} s + handshake {med['handshake']:.3f} s + flight "
          f"{med['flight']:.3f} s + exit {med['exit']:.3f} s = node {med['wall']:.3f} s; plant stop after it "
          f"{med['plant stop']:.3f} s")
    print(f"per step (median): flight {med['flight ms/step']:.3f} ms wall; cpu (whole process) node "
          f"{med['node cpu ms/step']:.3f} ms, plant {med['plant cpu ms/step']:.3f} ms")
    print(f"ratio to real time (median): {med['x real time (flight)']:.1f}x in flight, "
          f"{med['x real time (wall)']:.1f}x start to end")


if __name__ == "__main__":
    sys.exit(main())
