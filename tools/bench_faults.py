"""Lockstep landings under injected faults: how often the node lands, and how well.

Each fault case flies ``--runs`` landings (default 20) drawn as a campaign draws them
(:func:`mavguide.campaign.dispersions.draw_run`: start box, gusts, the realistic vehicle's
errors), each a real plant process (``plant-sim --faults``) and a real node process in
lockstep (:func:`mavguide.campaign.task.fly_run`). Per case it prints the landed fraction,
eps_r and eps_v p50/p95 of the touchdowns, and the count of each other outcome: ``crashed``
(a touchdown outside the landing bounds, node exit 7), ``aborted`` (no safe landing was
left: the node braked to the ground, exit 8), ``not landed`` (node exit 1: no
touchdown judged a landing, e.g. the vehicle lost), ``left`` (node exit 5: the vehicle left
the flight, e.g. its setpoint-loss failsafe took it to Hold) and ``failed`` (any other exit:
a silent vehicle, a timeout, a process error). The processes run at nice 10.

    python tools/bench_faults.py                       # every case, 20 runs each
    python tools/bench_faults.py --runs 4 --cases none thrust30
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from mavguide.campaign.dispersions import dispersions_from_dict, draw_run
from mavguide.campaign.task import fly_run

#: Starts above 3 km, so that every fault's onset comes in flight.
START = {"r0_low": [-200, -200, 3600], "r0_high": [200, 200, 4000], "v0_low": [-20, -20, -220],
         "v0_high": [20, 20, -180], "wind": "any"}
CASES = {
    "none": ("no fault", []),
    "thrust30": ("30 % thrust loss at 3 km", [{"unit": "motor", "type": "wrong", "parameter": 0.7,
                                               "at_altitude": 3000}]),
    "engine_off": ("engine off 2 s at 1 km", [{"unit": "motor", "type": "off", "duration": 2, "at_altitude": 1000}]),
    "engine_dead": ("engine off for good at 1 km (not survivable)", [{"unit": "motor", "type": "off",
                                                                     "at_altitude": 1000}]),
    "gps_off": ("GPS off 5 s at 1 km", [{"unit": "gps", "type": "off", "duration": 5, "at_altitude": 1000}]),
    "baro_stuck": ("baro stuck from 2 km", [{"unit": "baro", "type": "stuck", "at_altitude": 2000}]),
    "link_lost": ("offboard link lost 1.5 s at 1 km", [{"unit": "mavlink_signal", "type": "off", "duration": 1.5,
                                                        "at_altitude": 1000}]),
}
#: The lost link is the case of taking the vehicle back into offboard (the node's default leaves it to its failsafe).
NODE_ARGS = {"link_lost": ("--take-back",)}
OUTCOMES = {0: "landed", 7: "crashed", 8: "aborted", 1: "not landed", 5: "left"}


def fly_case(name: str, runs: int, seed: int, workers: int, timeout: float) -> list[dict]:
    d = dispersions_from_dict({**START, "faults": [CASES[name][1]]})
    inputs = [draw_run(d, seed, k) for k in range(runs)]
    node_args = NODE_ARGS.get(name, ())
    with ThreadPoolExecutor(workers) as pool:
        return [r.row for r in pool.map(lambda i: fly_run(i, timeout=timeout, node_args=node_args), inputs)]


def summarise(name: str, rows: list[dict]) -> dict:
    outcome = [OUTCOMES.get(r["node_exit"], "failed") for r in rows]
    touched = [r for r in rows if r.get("eps_r") is not None]
    er = np.array([r["eps_r"] for r in touched], float)
    ev = np.array([r["eps_v"] for r in touched], float)

    def pct(x, q):
        return float(np.percentile(x, q)) if x.size else None

    return {"case": name, "fault": CASES[name][0], "runs": len(rows), "landed": outcome.count("landed") / len(rows),
            "eps_r_p50": pct(er, 50), "eps_r_p95": pct(er, 95), "eps_v_p50": pct(ev, 50), "eps_v_p95": pct(ev, 95),
            "crashed": outcome.count("crashed"), "aborted": outcome.count("aborted"),
            "not_landed": outcome.count("not landed"), "left": outcome.count("left"),
            "failed": outcome.count("failed"), "messages": sorted({r["message"] for r in rows if r["message"]})[:3]}


def _cell(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def table(summaries: list[dict]) -> str:
    lines = ["| fault | runs | landed | eps_r p50 / p95 (m) | eps_v p50 / p95 (m/s) | crashed | aborted | not landed "
             "| left | failed |", "|---|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(f"| {s['fault']} | {s['runs']} | {100 * s['landed']:.0f} % | {_cell(s['eps_r_p50'])} / "
                     f"{_cell(s['eps_r_p95'])} | {_cell(s['eps_v_p50'])} / {_cell(s['eps_v_p95'])} | {s['crashed']} "
                     f"| {s['aborted']} | {s['not_landed']} | {s['left']} | {s['failed']} |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed", type=int, default=29)
    p.add_argument("--workers", type=int, default=1, help="landings at once (default 1)")
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    p.add_argument("--timeout", type=float, default=240.0, help="wall s per landing")
    p.add_argument("--json", metavar="FILE", help="write the summaries and rows to FILE")
    args = p.parse_args()
    os.nice(10)
    summaries, rows = [], {}
    for name in args.cases:
        start = time.monotonic()
        rows[name] = fly_case(name, args.runs, args.seed, args.workers, args.timeout)
        summaries.append(summarise(name, rows[name]))
        print(f"{name}: {json.dumps(summaries[-1])} ({time.monotonic() - start:.0f} s)", file=sys.stderr, flush=True)
    print(table(summaries))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"summaries": summaries, "rows": rows}, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
