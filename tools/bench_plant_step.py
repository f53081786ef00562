#!/usr/bin/env python3
"""Benchmark: wall time of one plant step, compiled RK4 against scipy's DOP853 (the two truth methods).

In one process, for each integrator (``Dynamics(method=...)``), this prints the
median microseconds per ``Dynamics.step`` (20 ms, Falcon 9 at 9 km, 400 m/s) for
a plain step, a step with a gust switch inside it and a HOLD step; then the
plant's integration cost of a whole 45 s lockstep landing (2250 steps). The
machine is shared and noisy: each figure is the median of ``--repeat`` batches.
The compiled kernel is warmed up (and its numba cache filled) before timing.

    python tools/bench_plant_step.py [--steps 2000] [--repeat 7]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from mavguide.model.gusts import GustProfile
from mavguide.truth.dynamics import HOLD, METHODS, VECTOR, Dynamics, ThrustLaw

DT = 0.02
R0 = np.array([300.0, -200.0, 9000.0])
V0 = np.array([-30.0, 20.0, -400.0])
LAW = ThrustLaw(VECTOR, [0.3, -0.2, 11.0])
T_SWITCH = 0.0123  # a gust switch inside the step [0, 0.02]
GUSTS = GustProfile([T_SWITCH], [[3.0, -2.0], [-8.0, 5.0]])
CASES = {
    "plain step": (0.03, LAW),  # [0.03, 0.05]: no switch inside
    "gust switch inside": (0.0, LAW),
    "HOLD law": (0.03, ThrustLaw(HOLD)),
}


def median_us(fn, steps: int, repeat: int) -> float:
    """Median over ``repeat`` batches of the mean microseconds per call of ``fn``."""
    per_call = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(steps):
            fn()
        per_call.append((time.perf_counter() - start) / steps * 1e6)
    return statistics.median(per_call)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="RK4 steps per batch (DOP853: 1/20)")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)
    dyns = {m: Dynamics(gusts=GUSTS, method=m) for m in METHODS}
    for dyn in dyns.values():
        dyn.step(0.0, R0, V0, DT, LAW)  # warm-up: compile / load the numba cache
    results = {}
    for name, (t0, law) in CASES.items():
        for m, dyn in dyns.items():
            steps = args.steps if m == "rk4" else max(1, args.steps // 20)
            results[name, m] = median_us(lambda dyn=dyn, t0=t0, law=law: dyn.step(t0, R0, V0, DT, law),
                                         steps, args.repeat)
    print(f"{'case':<20} " + " ".join(f"{m + ' us/step':>16}" for m in METHODS) + f" {'speed-up':>9}")
    for name in CASES:
        old, new = results[name, "dop853"], results[name, "rk4"]
        print(f"{name:<20} {new:16.2f} {old:16.2f} {old / new:8.0f}x")
    landing = int(45.0 / DT)
    new, old = results["plain step", "rk4"], results["plain step", "dop853"]
    print(f"45 s landing ({landing} steps): rk4 {new * landing / 1e3:.1f} ms, "
          f"dop853 {old * landing / 1e3:.0f} ms of plant integration")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
