#!/usr/bin/env python3
"""Benchmark: closed-loop SITL landings in lockstep (plant_sim + mavguide node).

Each run starts a real plant process and a real guidance node (UDP on
loopback, lockstep), with a random initial state in the paper's ranges and
random-direction gusts that the guidance does not know. It prints, per run and
in summary: touchdown eps_r and eps_v (from the plant), the node's energy
against the open-loop Algorithm 1 plan that knows the gusts (the paper's
setting), and the wall time (whole node process, and the flight alone).

    python tools/bench_sitl.py [--runs 20] [--seed 1] [--wind any] [--wind-model airspeed]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide.defaults import WIND_MODEL  # noqa: E402
from mavguide.guidance.algorithm1 import plan_landing  # noqa: E402
from mavguide.model.gusts import GustProfile  # noqa: E402
from mavguide.model.perturbation import WIND_MODELS  # noqa: E402
from mavguide.model.physics import Environment  # noqa: E402
from plant_sim.harness import child_env, free_udp_port  # noqa: E402

RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def fly_once(r0, v0, wind: str, seed: int, workdir: Path, telemetry: bool, timeout: float = 120.0,
             wind_model: str = WIND_MODEL) -> dict:
    """One lockstep landing; returns the plant's touchdown event and the node's summary."""
    port, gcs = free_udp_port(), free_udp_port()
    wind_file = workdir / f"wind_{seed}.json"
    plant_cmd = [sys.executable, "-m", "mavguide", "plant-sim", "--lockstep", "--exit-on-touchdown",
                 "--r0", *map(str, r0), "--v0", *map(str, v0), "--wind", wind, "--seed", str(seed),
                 "--wind-model", wind_model, "--write-wind", str(wind_file),
                 "--offboard", f"127.0.0.1:{port}", "--gcs", f"127.0.0.1:{gcs}"]
    node_cmd = [sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--json", "--quiet",
                "--wind-model", wind_model]
    if not telemetry:
        node_cmd.append("--no-telemetry")
    with open(workdir / "plant.err", "w") as plant_err:
        plant = subprocess.Popen(plant_cmd, stdout=subprocess.PIPE, stderr=plant_err, text=True, env=child_env())
        try:
            start = time.monotonic()
            node = subprocess.run(node_cmd, capture_output=True, text=True, timeout=timeout, env=child_env())
            wall = time.monotonic() - start
            if node.returncode != 0:
                raise RuntimeError(f"node exited {node.returncode}: {node.stderr.strip()[-300:]}")
            plant_out, _ = plant.communicate(timeout=10)
        finally:
            if plant.poll() is None:
                plant.kill()
                plant.wait()
    touchdown = json.loads(plant_out.strip().splitlines()[-1])
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    gusts = GustProfile.from_dict(json.loads(wind_file.read_text()))
    return {"touchdown": touchdown, "summary": summary, "wall": wall, "gusts": gusts}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--wind", choices=("none", "uni", "any"), default="any")
    parser.add_argument("--telemetry", action="store_true", help="let the node publish on Zenoh (default off)")
    parser.add_argument("--wind-model", choices=tuple(WIND_MODELS), default=WIND_MODEL,
                        help="how the gusts enter the drag, for the plant (the truth), the node and the oracle plan")
    args = parser.parse_args(argv)
    rows = []
    print(f"{'run':>3} {'eps_r m':>10} {'eps_v m/s':>10} {'T s':>7} {'energy/oracle-1':>16} "
          f"{'plans':>6} {'plan ms med/max':>16} {'wall s':>7} {'flight s':>9}")
    with tempfile.TemporaryDirectory(prefix="bench_sitl_") as tmp:
        for k in range(args.runs):
            rng = np.random.default_rng([args.seed, k])
            r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000]).round(3)
            v0 = rng.uniform([-100, -100, -500], [100, 100, -300]).round(3)
            out = fly_once(r0, v0, args.wind, args.seed * 1000 + k, Path(tmp), args.telemetry,
                           wind_model=args.wind_model)
            oracle = plan_landing(r0, v0, RF, VF, Environment(gusts=out["gusts"], wind_model=args.wind_model))
            td, sm = out["touchdown"], out["summary"]
            row = (td["eps_r"], td["eps_v"], td["t"], sm["energy"] / oracle.cost - 1.0,
                   sm["plans"], sm["plan_compute_median_s"], sm["plan_compute_max_s"], out["wall"], sm["wall_flight_s"])
            rows.append(row)
            print(f"{k:>3} {row[0]:>10.3e} {row[1]:>10.3e} {row[2]:>7.2f} {row[3]:>+16.2e} {row[4]:>6d} "
                  f"{row[5] * 1e3:>7.2f}/{row[6] * 1e3:<8.2f} {row[7]:>7.2f} {row[8]:>9.2f}", flush=True)
    a = np.array(rows)
    print()
    print(f"runs: {len(rows)}  wind: {args.wind} (unknown to the guidance), wind model {args.wind_model}")
    print(f"touchdown eps_r  mean {a[:, 0].mean():.3e} m    max {a[:, 0].max():.3e} m    (target mean <= 1e-2)")
    print(f"touchdown eps_v  mean {a[:, 1].mean():.3e} m/s  max {a[:, 1].max():.3e} m/s  (target mean <= 2e-2)")
    print(f"energy vs oracle open-loop plan: mean {a[:, 3].mean():+.2e}  max |.| {np.abs(a[:, 3]).max():.2e}"
          "  (target within 1e-3)")
    print(f"plan compute: median {statistics.median(a[:, 5]) * 1e3:.2f} ms, max {a[:, 6].max() * 1e3:.2f} ms")
    per_45 = a[:, 7] / a[:, 2] * 45.0
    print(f"wall per landing: median {statistics.median(a[:, 7]):.2f} s "
          f"(flight alone {statistics.median(a[:, 8]):.2f} s); "
          f"scaled to a 45 s landing: median {statistics.median(per_45):.2f} s, max {per_45.max():.2f} s "
          "(target < 5 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
