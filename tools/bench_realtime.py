"""Benchmark: how evenly a real-time plant steps, seen from a ground station.

Each run starts ``plant-sim --speedup K`` (real time, not lockstep) and a guidance node that lands
it. A ground-station client on the plant's GCS link asks for LOCAL_POSITION_NED at every frame
(MAV_CMD_SET_MESSAGE_INTERVAL, 1/rate) and stamps each on arrival, from the scenario's start to the
touchdown (their STATUSTEXTs). Frame k is due at
``t0 + time_boot_ms / 1000 / K``; the bench prints, per run and over all runs:

- the step jitter: how far each interval between two arrivals is from its due interval
  (``|dt_wall - dt_boot / K|``), p50, p99 and max, in ms;
- the lateness: each arrival after its due time, with t0 the earliest arrival (p99, max, ms);
- frames missed (a gap in time_boot_ms of more than one step).

    python tools/bench_realtime.py --runs 3 [--speedup 1] [--seconds 20]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink import mavutil  # noqa: E402

from mavguide import launcher  # noqa: E402
from mavguide.defaults import PLANT_RATE  # noqa: E402
from mavguide.launcher import free_udp_port, mavguide_command  # noqa: E402

LPN = mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


@dataclass(frozen=True)
class Steps:
    """The frames one run's ground station received: (arrival s, time_boot_ms) each."""

    frames: tuple[tuple[float, int], ...]
    speedup: float

    def jitter_ms(self) -> list[float]:
        pairs = zip(self.frames, self.frames[1:], strict=False)
        return [1e3 * abs((t1 - t0) - (b1 - b0) / 1e3 / self.speedup) for (t0, b0), (t1, b1) in pairs]

    def lateness_ms(self) -> list[float]:
        offsets = [t - b / 1e3 / self.speedup for t, b in self.frames]
        first = min(offsets)
        return [1e3 * (o - first) for o in offsets]

    def missed(self, rate: float) -> int:
        step_ms = 1e3 / rate
        return sum(max(round((b1 - b0) / step_ms) - 1, 0) for (_, b0), (_, b1) in zip(self.frames, self.frames[1:],
                                                                                       strict=False))


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(int(q * len(ordered)), len(ordered) - 1)] if ordered else float("nan")


def fly(speedup: float, seconds: float, rate: float) -> Steps:
    """One real-time landing; the GCS link's LOCAL_POSITION_NED at every frame for ``seconds`` wall s."""
    node_port, gcs_port = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    plant = launcher.start(mavguide_command("plant-sim", "--speedup", str(speedup), "--rate", str(rate),
                                            "--exit-on-touchdown", "--offboard", f"127.0.0.1:{node_port}",
                                            "--gcs", f"127.0.0.1:{gcs_port}"))
    node = launcher.start(mavguide_command("node", "--mavlink", f"udpin:127.0.0.1:{node_port}", "--quiet",
                                           "--no-telemetry"))
    frames: list[tuple[float, int]] = []
    try:
        if gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=60) is None:
            raise SystemExit("bench_realtime: no HEARTBEAT from the plant in 60 s")
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, LPN, 1e6 / rate,
                                  0, 0, 0, 0, 0)
        flying, end = False, time.monotonic() + 120.0
        while time.monotonic() < end and plant.poll() is None:
            msg = gcs.recv_match(type=["LOCAL_POSITION_NED", "STATUSTEXT"], blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                if "Scenario started" in msg.text and not flying:
                    flying, end = True, time.monotonic() + seconds
                elif "Touchdown" in msg.text:
                    break
            elif flying:
                frames.append((time.monotonic(), msg.time_boot_ms))
    finally:
        launcher.stop(node, plant)
        gcs.close()
    return Steps(tuple(frames), speedup)


def line(label: str, steps: list[Steps], rate: float) -> str:
    jitter = [j for s in steps for j in s.jitter_ms()]
    late = [x for s in steps for x in s.lateness_ms()]
    frames = sum(len(s.frames) for s in steps)
    missed = sum(s.missed(rate) for s in steps)
    worst_jitter, worst_late = max(jitter, default=float("nan")), max(late, default=float("nan"))
    return (f"{label:<6} {frames:7d} {missed:7d} {percentile(jitter, 0.5):8.3f} {percentile(jitter, 0.99):8.3f} "
            f"{worst_jitter:8.2f} {percentile(late, 0.99):8.2f} {worst_late:8.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="landings (default: 3)")
    parser.add_argument("--speedup", type=float, default=1.0, help="plant-sim --speedup (default: 1)")
    parser.add_argument("--rate", type=float, default=PLANT_RATE, help="plant-sim --rate, Hz (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="wall s of each flight to measure at most (default: 60, the whole flight at speed-up 1)")
    args = parser.parse_args()
    print(f"{args.runs} real-time landings at speed-up {args.speedup:g}, {args.rate:g} Hz; ms; "
          "jitter = |interval - due interval|, late = after the due time")
    print(f"{'run':<6} {'frames':>7} {'missed':>7} {'jit p50':>8} {'jit p99':>8} {'jit max':>8} {'late p99':>8} "
          f"{'late max':>8}")
    runs = []
    for k in range(args.runs):
        runs.append(fly(args.speedup, args.seconds, args.rate))
        print(line(str(k), runs[-1:], args.rate), flush=True)
    print(line("all", runs, args.rate))
    p99 = [percentile(s.jitter_ms(), 0.99) for s in runs]
    print(f"step jitter p99 median of runs: {statistics.median(p99):.3f} ms (target <= 2 ms on a quiet machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
