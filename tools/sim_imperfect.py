#!/usr/bin/env python3
"""In-process closed loop on an imperfect vehicle: the plant's own sensors, engine and true
dynamics, the node's guidance law, no MAVLink (fast: for tuning and for many runs).

The loop is the lockstep one: the answer to frame k is the command of step k. It is not
the SITL test (``tools/bench_sitl.py`` is): no link, no handshake; the numbers should
agree with it on the same profile.

    python tools/sim_imperfect.py [--runs 20] [--seed 1] [--profile realistic] [--estimator auto]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide.cli.node import guidance_knowledge  # noqa: E402
from mavguide.defaults import PLANT_RATE, WIND_MODEL  # noqa: E402
from mavguide.guidance.closed_loop.estimator import EstimatorSettings  # noqa: E402
from mavguide.guidance.closed_loop.law import ClosedLoopGuidance, GuidanceSettings  # noqa: E402
from mavguide.model.gusts import generate_gusts  # noqa: E402
from mavguide.model.physics import Environment  # noqa: E402
from mavguide.model.vehicle import FALCON9  # noqa: E402
from mavguide.truth.dynamics import Dynamics, touchdown_errors  # noqa: E402
from plant_sim.actuator import Actuator  # noqa: E402
from plant_sim.profile import PRESETS, VehicleProfile  # noqa: E402
from plant_sim.sensors import Sensors  # noqa: E402

RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def known(profile: VehicleProfile, estimator: str, walk: float):
    """What the node is told of the vehicle (the same function as ``mavguide node --profile``)."""
    return guidance_knowledge(profile, estimator, walk)


def fly(r0, v0, profile: VehicleProfile, settings: GuidanceSettings, seed: int, wind: str = "any",
        rate: float = PLANT_RATE, max_time: float = 200.0, wind_model: str = WIND_MODEL) -> dict:
    gusts = generate_gusts(wind, seed)
    dyn = Dynamics(profile.true_vehicle(FALCON9), gusts, None, wind_model=wind_model)
    actuator = Actuator(profile, rate)
    sensors = Sensors(profile, rate, seed, r0, v0)
    guidance = ClosedLoopGuidance(settings, Environment(wind_model=wind_model))
    dt = 1.0 / rate
    r, v = np.asarray(r0, dtype=float), np.asarray(v0, dtype=float)
    saturated = 0
    for k in range(int(max_time * rate)):
        t = k * dt
        r_m, v_m = sensors.reading[:3], sensors.reading[3:]
        a_c, _ = guidance.answer(t, dt, r_m, v_m)
        saturated += actuator.latch(a_c, k).clipped
        for start, duration, law in actuator.pieces(t):
            res = dyn.step(start, r, v, duration, law)
            if res.touchdown:
                guidance.finish(res.t)
                eps_r, eps_v = touchdown_errors(res.r, res.v, RF, VF)
                return {"landed": True, "t": res.t, "eps_r": eps_r, "eps_v": eps_v, "saturated": saturated,
                        "energy": guidance.stats.energy, "terminal": guidance.terminal_steps,
                        "vz": float(res.v[2]), "gusts": gusts,
                        "infeasible": guidance.stats.infeasible_plans, "bounded": guidance.stats.bounded_plans}
            r, v = res.r, res.v
        sensors.frame(r, v, started=True)
    return {"landed": False, "t": max_time, "eps_r": np.nan, "eps_v": np.nan, "saturated": saturated,
            "energy": guidance.stats.energy, "terminal": guidance.terminal_steps, "vz": np.nan, "gusts": gusts,
            "infeasible": guidance.stats.infeasible_plans, "bounded": guidance.stats.bounded_plans}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--profile", default="realistic", choices=tuple(PRESETS))
    p.add_argument("--estimator", default="auto", choices=("auto", "kalman", "observer"))
    p.add_argument("--walk", type=float, default=EstimatorSettings.disturbance_walk)
    p.add_argument("--freeze-tgo", type=float, default=GuidanceSettings.freeze_tgo)
    p.add_argument("--blind", action="store_true", help="the guidance is not told the profile")
    args = p.parse_args(argv)
    profile = PRESETS[args.profile]
    estimator, engine = known(PRESETS["ideal"] if args.blind else profile, args.estimator, args.walk)
    settings = GuidanceSettings(estimator=estimator, engine=engine, freeze_tgo=args.freeze_tgo)
    rows = []
    start = time.perf_counter()
    for k in range(args.runs):
        rng = np.random.default_rng([args.seed, k])
        r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000]).round(3)
        v0 = rng.uniform([-100, -100, -500], [100, 100, -300]).round(3)
        out = fly(r0, v0, profile, settings, args.seed * 1000 + k)
        rows.append(out)
        print(f"{k:>3} eps_r {out['eps_r']:.3e} eps_v {out['eps_v']:.3e} vz {out['vz']:+.3f} t {out['t']:.2f} "
              f"sat {out['saturated']} terminal {out['terminal']} bounded/infeasible plans "
              f"{out['bounded']}/{out['infeasible']}", flush=True)
    a = np.array([[o["eps_r"], o["eps_v"]] for o in rows if o["landed"]])
    print(f"profile {args.profile}: {len(a)}/{args.runs} touched down in {time.perf_counter() - start:.1f} s")
    for name, col in (("eps_r", a[:, 0]), ("eps_v", a[:, 1])):
        print(f"{name}: mean {col.mean():.3e}  p95 {np.percentile(col, 95):.3e}  max {col.max():.3e}  "
              f"median {statistics.median(col):.3e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
