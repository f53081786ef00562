#!/usr/bin/env python3
"""Benchmark: campaign throughput, the embedded cluster and a loopback ``dask scheduler`` with workers.

Flies the same small campaign (landings from 300 m by default, the default gusts
and vehicle errors) twice: on the embedded cluster (one worker per core) and on a
real ``dask scheduler`` + ``--workers`` ``dask worker`` processes on loopback. Prints
landings per minute (with and without the one-off warm-up), where a run's wall
time goes (the medians of each run's ``timings``: process start, handshake, flight,
the plant's stop, the rest of the task) and what a 64-core cluster would give from
the measured cost per landing. First, one landing on new processes shows what the
warm processes save (their start: interpreters, imports, numba's cached kernels,
and the wait for the plant's next heartbeat).

    python tools/bench_campaign.py [--runs 20] [--workers 2] [--paper-box]
"""
from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide import launcher  # noqa: E402
from mavguide.campaign import Dispersions, dispersions_from_dict, draw_run, fly_run, run_campaign  # noqa: E402
from mavguide.executor import Remote  # noqa: E402
from mavguide.launcher import free_port  # noqa: E402

LOW = {"r0_low": [-50, -50, 300], "r0_high": [50, 50, 320], "v0_low": [-5, -5, -40], "v0_high": [5, 5, -30]}


def median(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def fresh(dispersions: Dispersions) -> None:
    """One landing on new processes (how every run flew before the warm processes)."""
    result = fly_run(draw_run(dispersions, 1, 0))
    t = {key: result.timings.get(key, float("nan")) for key in
         ("node_start_s", "handshake_s", "flight_s", "exit_s", "stop_s", "node_cpu_s", "plant_cpu_s")}
    sim_t = result.row.get("t") or float("nan")
    print(f"one landing on new processes: task {result.wall_s:.2f} s = node start {t['node_start_s']:.2f} s + "
          f"handshake {t['handshake_s']:.2f} s + flight {t['flight_s']:.2f} s + exit {t['exit_s']:.2f} s "
          f"+ plant stop {t['stop_s']:.2f} s + the rest; cpu node {t['node_cpu_s']:.2f} s, plant "
          f"{t['plant_cpu_s']:.2f} s; {sim_t / t['flight_s']:.1f}x real time in flight, "
          f"{sim_t / result.wall_s:.1f}x for the task")


def measure(label: str, dispersions: Dispersions, runs: int, out: Path, **where) -> None:
    with open("/dev/null", "w") as null:
        result = run_campaign(dispersions, out, runs, seed=1, log=lambda m: None, progress=null, **where)
    runs_s = result.wall_s - result.warm_up_s
    print(f"{label}: {runs} runs ({result.counts}) on {result.workers} worker(s): {result.wall_s:.1f} s wall, "
          f"warm-up {result.warm_up_s:.1f} s; {60 * runs / result.wall_s:.1f} landings/min "
          f"({60 * runs / runs_s:.1f} without the warm-up)")
    flown = [json.loads(p.read_text()) for p in sorted(out.glob("runs/*/result.json"))]
    timings = [f.get("timings", {}) for f in flown]
    task = median(f["row"].get("wall_s") for f in flown)
    parts = {name: median(t.get(key) for t in timings) for name, key in (
        ("process start", "start_s"), ("handshake", "handshake_s"), ("flight", "flight_s"),
        ("plant stop", "stop_s"))}
    print("  per run (median): node run " + f"{task:.2f} s = " + " + ".join(
        f"{name} {value:.2f} s" for name, value in parts.items() if name not in ("process start", "plant stop"))
        + f"; then plant stop {parts['plant stop']:.2f} s; process start {parts['process start']:.2f} s "
          f"(warm processes: paid in the warm-up); sim touchdown time "
          f"{median(f['row'].get('t') for f in flown):.1f} s")
    per_core = runs_s * result.workers / runs
    print(f"  cost {per_core:.2f} core-seconds per landing: 64 cores would give ~{64 * 60 / per_core:.0f} "
          "landings/min")


def wait_for_workers(address: str, n: int, timeout: float = 60.0) -> None:
    from distributed import Client

    with Client(address, timeout=timeout) as client:
        client.wait_for_workers(n, timeout=timeout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--paper-box", action="store_true", help="the paper's initial states (45 s landings)")
    args = parser.parse_args(argv)
    dispersions = Dispersions() if args.paper_box else dispersions_from_dict(LOW)
    dask = str(Path(sys.executable).with_name("dask"))
    fresh(dispersions)
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as tmp:
        measure("embedded cluster", dispersions, args.runs, Path(tmp) / "embedded", workers=args.workers)
        port = free_port(socket.SOCK_STREAM)
        address = f"tcp://127.0.0.1:{port}"
        procs = [launcher.start([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"])]
        try:
            procs += [launcher.start([dask, "worker", address, "--nthreads", "1", "--no-dashboard"])
                      for _ in range(args.workers)]
            wait_for_workers(address, args.workers)
            measure(f"dask scheduler + {args.workers} dask worker", dispersions, args.runs, Path(tmp) / "cluster",
                    scheduler=Remote(address))
        finally:
            launcher.stop(*reversed(procs), timeout=20.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
