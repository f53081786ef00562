#!/usr/bin/env python3
"""Benchmark: campaign throughput, embedded LocalCluster and a loopback ``dask scheduler`` with workers.

Flies the same small campaign (landings from 300 m by default, the default gusts
and vehicle errors) twice: on the embedded cluster (one worker per core) and on a
real ``dask scheduler`` + ``--workers`` ``dask worker`` processes on loopback. Prints
landings per minute (with and without the one-off warm-up) and where a run's wall
time goes: the flight (the node's own account) and the rest (two processes
starting: interpreters, imports, numba's cached kernels, the MAVLink handshake).

    python tools/bench_campaign.py [--runs 20] [--workers 2] [--paper-box]
"""
from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide.campaign import Dispersions, dispersions_from_dict, run_campaign  # noqa: E402
from plant_sim.harness import child_env, free_port  # noqa: E402

LOW = {"r0_low": [-50, -50, 300], "r0_high": [50, 50, 320], "v0_low": [-5, -5, -40], "v0_high": [5, 5, -30]}


def measure(label: str, dispersions: Dispersions, runs: int, out: Path, **where) -> None:
    result = run_campaign(dispersions, out, runs, seed=1, log=lambda m: None, progress=open("/dev/null", "w"),
                          **where)
    rows = [json.loads(p.read_text())["row"] for p in sorted(out.glob("runs/*/result.json"))]
    wall = [r["wall_s"] for r in rows if r.get("wall_s")]
    flight = [r["flight_wall_s"] for r in rows if r.get("flight_wall_s")]
    t = [r["t"] for r in rows if r.get("t")]
    runs_s = result.wall_s - result.warm_up_s
    print(f"{label}: {runs} runs ({result.counts}) on {result.workers} worker(s): {result.wall_s:.1f} s wall, "
          f"warm-up {result.warm_up_s:.1f} s; {60 * runs / result.wall_s:.1f} landings/min "
          f"({60 * runs / runs_s:.1f} without the warm-up)")
    print(f"  per run (median): wall {statistics.median(wall):.2f} s = flight {statistics.median(flight):.2f} s "
          f"+ process start and handshake {statistics.median(wall) - statistics.median(flight):.2f} s; "
          f"sim touchdown time {statistics.median(t):.1f} s")
    per_core = runs_s * result.workers / runs
    print(f"  cost {per_core:.2f} core-seconds per landing: 64 cores would give ~{64 * 60 / per_core:.0f} landings/min")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--paper-box", action="store_true", help="the paper's initial states (45 s landings)")
    args = parser.parse_args(argv)
    dispersions = Dispersions() if args.paper_box else dispersions_from_dict(LOW)
    dask = str(Path(sys.executable).with_name("dask"))
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as tmp:
        measure("embedded LocalCluster", dispersions, args.runs, Path(tmp) / "embedded", workers=args.workers)
        port = free_port(socket.SOCK_STREAM)
        address = f"tcp://127.0.0.1:{port}"
        procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=child_env())]
        try:
            time.sleep(3.0)
            procs += [subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=child_env())
                      for _ in range(args.workers)]
            time.sleep(5.0)
            measure(f"dask scheduler + {args.workers} dask worker", dispersions, args.runs, Path(tmp) / "cluster",
                    scheduler=address)
        finally:
            for proc in reversed(procs):
                proc.terminate()
                proc.wait(20)
    return 0


if __name__ == "__main__":
    sys.exit(main())
