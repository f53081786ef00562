"""Benchmark: how evenly a real-time plant steps, seen from a ground station.

Each run starts ``plant-sim --speedup K`` (real time, not lockstep) and a guidance node that lands
it. A ground-station client on the plant's GCS link asks for LOCAL_POSITION_NED at every frame
(MAV_CMD_SET_MESSAGE_INTERVAL, 1/rate) and stamps each on arrival, from the scenario's start to the
touchdown (their STATUSTEXTs). The arrival is the kernel's receive stamp of the datagram
(SO_TIMESTAMPNS: when the plant's send reached the socket, whenever this reader then runs), so
the figures are the plant's stepping, not this process's scheduling; the reader's own clock
after its wake-up is printed beside them. Frame k is due at ``t0 + time_boot_ms / 1000 / K``;
the bench prints, per run and over all runs:

- the step jitter: how far each interval between two arrivals is from its due interval
  (``|dt_wall - dt_boot / K|``), p50, p99 and max, in ms;
- the lateness: each arrival after its due time, with t0 the earliest arrival (p99, max, ms);
- frames missed (a gap in time_boot_ms of more than one step);
- the step jitter p99 with the reader's own stamps instead (``reader p99``).

    python tools/bench_realtime.py --runs 3 [--speedup 1] [--seconds 20]
"""
from __future__ import annotations

import argparse
import select
import socket
import statistics
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide import launcher  # noqa: E402
from mavguide.defaults import PLANT_RATE  # noqa: E402
from mavguide.launcher import free_udp_port, mavguide_command  # noqa: E402
from mavguide.mavlink.datagram import DatagramParser  # noqa: E402
from mavguide.mavlink.dialect import mavlink  # noqa: E402

LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
TIMESPEC = struct.Struct("@qq")  # SCM_TIMESTAMPNS: struct timespec (s, ns)
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux's value; Python's socket module does not name it


@dataclass(frozen=True)
class Steps:
    """The frames one run's ground station received: (arrival s, time_boot_ms) each."""

    frames: tuple[tuple[float, int], ...]
    speedup: float

    def jitter_ms(self) -> list[float]:
        return _jitter_ms(self.frames, self.speedup)
    def lateness_ms(self) -> list[float]:
        offsets = [t - b / 1e3 / self.speedup for t, b in self.frames]
        first = min(offsets)
        return [1e3 * (o - first) for o in offsets]

    def missed(self, rate: float) -> int:
        step_ms = 1e3 / rate
        return sum(max(round((b1 - b0) / step_ms) - 1, 0) for (_, b0), (_, b1) in zip(self.frames, self.frames[1:],
                                                                                       strict=False))


def _jitter_ms(frames, speedup: float) -> list[float]:
    pairs = zip(frames, frames[1:], strict=False)
    return [1e3 * abs((t1 - t0) - (b1 - b0) / 1e3 / speedup) for (t0, b0), (t1, b1) in pairs]


class GroundStation:
    """The GCS link's end: a UDP socket whose datagrams carry the kernel's receive stamp."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.bind(("127.0.0.1", port))
        self.plant: tuple[str, int] | None = None
        self._parser = DatagramParser()
        self._mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def receive(self, timeout: float) -> list[tuple[float, float, object]]:
        """The messages of the next datagram within ``timeout`` s: (kernel stamp, reader stamp,
        message) each, both stamps on CLOCK_REALTIME."""
        if not select.select([self.sock], [], [], timeout)[0]:
            return []
        data, ancillary, _, addr = self.sock.recvmsg(65536, socket.CMSG_SPACE(TIMESPEC.size))
        read = time.time()
        self.plant = addr
        kernel = next((TIMESPEC.unpack(d[:TIMESPEC.size]) for level, kind, d in ancillary
                       if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS), None)
        stamp = read if kernel is None else kernel[0] + kernel[1] * 1e-9
        parsed = self._parser.parse(data)
        return [] if parsed is None else [(stamp, read, m) for m in parsed.messages]

    def ask_every_frame(self, rate: float) -> None:
        assert self.plant is not None
        msg = self._mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, LPN, 1e6 / rate,
                                            0, 0, 0, 0, 0)
        self.sock.sendto(msg.pack(self._mav), self.plant)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(int(q * len(ordered)), len(ordered) - 1)] if ordered else float("nan")


def fly(speedup: float, seconds: float, rate: float) -> tuple[Steps, Steps]:
    """One real-time landing; the GCS link's LOCAL_POSITION_NED at every frame for ``seconds`` wall s,
    stamped by the kernel and by the reader."""
    node_port, gcs_port = free_udp_port(), free_udp_port()
    gcs = GroundStation(gcs_port)
    plant = launcher.start(mavguide_command("plant-sim", "--speedup", str(speedup), "--rate", str(rate),
                                            "--exit-on-touchdown", "--offboard", f"127.0.0.1:{node_port}",
                                            "--gcs", f"127.0.0.1:{gcs_port}"))
    node = launcher.start(mavguide_command("node", "--mavlink", f"udpin:127.0.0.1:{node_port}", "--quiet",
                                           "--no-telemetry"))
    frames: list[tuple[float, float, int]] = []
    try:
        heard = time.monotonic() + 60.0
        while gcs.plant is None and time.monotonic() < heard:
            gcs.receive(0.5)
        if gcs.plant is None:
            raise SystemExit("bench_realtime: nothing from the plant in 60 s")
        gcs.ask_every_frame(rate)
        flying, end = False, time.monotonic() + 120.0
        while time.monotonic() < end and plant.poll() is None:
            for kernel, read, msg in gcs.receive(0.5):
                if msg.get_type() == "STATUSTEXT":
                    if "Scenario started" in msg.text and not flying:
                        flying, end = True, time.monotonic() + seconds
                    elif "Touchdown" in msg.text:
                        end = 0.0
                elif msg.get_type() == "LOCAL_POSITION_NED" and flying:
                    frames.append((kernel, read, msg.time_boot_ms))
    finally:
        launcher.stop(node, plant)
        gcs.sock.close()
    return (Steps(tuple((k, b) for k, _, b in frames), speedup), Steps(tuple((r, b) for _, r, b in frames), speedup))


def line(label: str, steps: list[Steps], readers: list[Steps], rate: float) -> str:
    jitter = [j for s in steps for j in s.jitter_ms()]
    late = [x for s in steps for x in s.lateness_ms()]
    frames = sum(len(s.frames) for s in steps)
    missed = sum(s.missed(rate) for s in steps)
    worst_jitter, worst_late = max(jitter, default=float("nan")), max(late, default=float("nan"))
    return (f"{label:<6} {frames:7d} {missed:7d} {percentile(jitter, 0.5):8.3f} {percentile(jitter, 0.99):8.3f} "
            f"{worst_jitter:8.2f} {percentile(late, 0.99):8.2f} {worst_late:8.2f} "
            f"{percentile([j for s in readers for j in s.jitter_ms()], 0.99):10.3f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="landings (default: 3)")
    parser.add_argument("--speedup", type=float, default=1.0, help="plant-sim --speedup (default: 1)")
    parser.add_argument("--rate", type=float, default=PLANT_RATE, help="plant-sim --rate, Hz (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="wall s of each flight to measure at most (default: 60, the whole flight at speed-up 1)")
    args = parser.parse_args()
    print(f"{args.runs} real-time landings at speed-up {args.speedup:g}, {args.rate:g} Hz; ms; "
          "jitter = |interval - due interval|, late = after the due time; kernel receive stamps "
          "(reader p99: the reader's own)")
    print(f"{'run':<6} {'frames':>7} {'missed':>7} {'jit p50':>8} {'jit p99':>8} {'jit max':>8} {'late p99':>8} "
          f"{'late max':>8} {'reader p99':>10}")
    runs, readers = [], []
    for k in range(args.runs):
        kernel, reader = fly(args.speedup, args.seconds, args.rate)
        runs.append(kernel)
        readers.append(reader)
        print(line(str(k), runs[-1:], readers[-1:], args.rate), flush=True)
    print(line("all", runs, readers, args.rate))
    p99 = [percentile(s.jitter_ms(), 0.99) for s in runs]
    print(f"step jitter p99 median of runs: {statistics.median(p99):.3f} ms (target <= 2 ms on a quiet machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
