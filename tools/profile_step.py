#!/usr/bin/env python3
"""Profile: where a lockstep step's time goes, function by function, in the real plant and node.

One lockstep landing of a real ``plant-sim`` process and a real ``mavguide node`` process over UDP
on loopback, each with chosen functions wrapped by a ``perf_counter`` timer (inclusive wall time,
waits included, about 0.3 us of overhead per call). It prints, per process, each function's calls,
its slowest call (a kernel's load lands in the first), its time per call without that one and per
step of the landing (the steps are the setpoints the node sent), in the order given.
A function costs several times more inside the loop than in a ``timeit`` loop (the step runs many
others between two of its calls), which is why it is measured here.

    python tools/profile_step.py [--profile realistic] [--telemetry]
        [--plant plant_sim.vehicle:PlantVehicle.latch ...] [--node mavguide.node.node:GuidanceNode.absorb ...]

A function is ``module:qualified.name`` (a function or a method; not a property).
"""
from __future__ import annotations

import argparse
import atexit
import importlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide.launcher import free_udp_port  # noqa: E402

#: What each side does in a step, outermost first.
PLANT = (
    "plant_sim.app:PlantApp._read", "plant_sim.links:UdpLink.receive", "plant_sim.links:UdpLink.parse",
    "plant_sim.vehicle:PlantVehicle.handle", "plant_sim.vehicle:PlantVehicle.latch",
    "plant_sim.vehicle:PlantVehicle._fly", "mavguide.truth.dynamics:Dynamics.step",
    "plant_sim.vehicle:PlantVehicle.emit_frame", "plant_sim.services.telemetry:TelemetryService.build",
    "plant_sim.app:PlantApp._flush", "plant_sim.links:UdpLink.send", "plant_sim.links:UdpLink.flush",
    "plant_sim.vehicle:PlantVehicle.wall_tasks",
)
NODE = (
    "mavguide.node.node:GuidanceNode._answer", "mavguide.mavlink.datagram:DatagramParser.parse",
    "mavguide.node.node:GuidanceNode.absorb",
    "mavguide.node.node:GuidanceNode._answer_state", "mavguide.guidance.closed_loop.law:ClosedLoopGuidance.answer",
    "mavguide.guidance.closed_loop.law:ClosedLoopGuidance.observe",
    "mavguide.guidance.closed_loop.law:ClosedLoopGuidance.estimate",
    "mavguide.guidance.closed_loop.law:ClosedLoopGuidance.update",
    "mavguide.guidance.closed_loop.law:ClosedLoopGuidance.command",
    "mavguide.node.node:GuidanceNode.send_setpoint", "mavguide.node.link:NodeLink.send",
)


def _resolve(spec: str):
    """The object holding ``spec``'s function and its attribute name; ValueError naming what is wrong."""
    module, _, path = spec.partition(":")
    if not path:
        raise ValueError(f"{spec!r} is not module:qualified.name")
    try:
        owner = importlib.import_module(module)
        *parents, name = path.split(".")
        for part in parents:
            owner = getattr(owner, part)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"{spec}: {exc}") from None
    if not callable(getattr(owner, name, None)) or isinstance(getattr(owner, name), property):
        raise ValueError(f"{spec} is not a function or a method")
    return owner, name


def _timed(func, totals: list):
    """``func`` adding each call's seconds, the count and the slowest call to ``totals``."""
    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return func(*args, **kwargs)
        finally:
            took = time.perf_counter() - start
            totals[0] += took
            totals[1] += 1
            totals[2] = max(totals[2], took)
    return timed


def child(out: str, specs: list[str], argv: list[str]) -> int:
    """Run ``mavguide ARGV`` with ``specs`` timed; their totals go to ``out`` (JSON) at exit."""
    totals = {spec: [0.0, 0, 0.0] for spec in specs}
    for spec in specs:
        owner, name = _resolve(spec)
        setattr(owner, name, _timed(getattr(owner, name), totals[spec]))
    atexit.register(lambda: Path(out).write_text(json.dumps(totals)))
    from mavguide.cli.main import main as mavguide_main

    sys.argv = ["mavguide", *argv]
    return mavguide_main()


def land(args, work: Path) -> tuple[dict, dict, dict]:
    """One landing of the two wrapped processes; (plant totals, node totals, node summary)."""
    port = free_udp_port()
    profile = ["--profile", args.profile]
    plant = ["plant-sim", "--lockstep", "--exit-on-touchdown", "--offboard", f"127.0.0.1:{port}",
             "--no-gcs", "--seed", str(args.seed), *profile]  # as a campaign's landing
    node = ["node", "--mavlink", f"udpin:127.0.0.1:{port}", "--json", "--quiet", *profile,
            *([] if args.telemetry else ["--no-telemetry"])]

    def start(role: str, specs: list[str], argv: list[str]) -> subprocess.Popen:
        command = [sys.executable, __file__, "--child", str(work / f"{role}.json"), *specs, "--", *argv]
        return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=(work / f"{role}.log").open("w"),
                                text=True)

    plant_proc = start("plant", args.plant, plant)
    node_proc = start("node", args.node, node)
    try:
        out, _ = node_proc.communicate(timeout=args.timeout)
        if node_proc.returncode == 0:
            plant_proc.wait(timeout=30)  # it exits at the vehicle's rest
    except subprocess.TimeoutExpired:
        pass
    finally:
        for proc in (node_proc, plant_proc):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    for role, proc in (("node", node_proc), ("plant", plant_proc)):
        if proc.returncode != 0:
            raise SystemExit(f"profile_step.py: the {role} exited {proc.returncode}; the end of its log:\n"
                             f"{(work / f'{role}.log').read_text()[-1500:]}")
    summary = json.loads(out.strip().splitlines()[-1])
    return (json.loads((work / "plant.json").read_text()), json.loads((work / "node.json").read_text()), summary)


def print_table(role: str, totals: dict, steps: int) -> None:
    print(f"{role}: {'function':46s} {'calls':>7s} {'slowest ms':>10s} {'us/call':>8s} {'us/step':>8s}")
    for spec, (seconds, calls, slowest) in totals.items():
        rest = seconds - slowest
        per_call = 1e6 * rest / (calls - 1) if calls > 1 else 1e6 * seconds
        print(f"{role}: {spec.split(':', 1)[1]:46s} {calls:7d} {1e3 * slowest:10.2f} {per_call:8.1f} "
              f"{1e6 * rest / steps:8.1f}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        split = argv.index("--")
        return child(argv[1], argv[2:split], argv[split + 1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="ideal", help="both sides' vehicle profile (default ideal)")
    parser.add_argument("--telemetry", action="store_true", help="let the node publish on Zenoh (default off)")
    parser.add_argument("--seed", type=int, default=1, help="the plant's seed: gusts and initial state")
    parser.add_argument("--plant", nargs="+", default=list(PLANT), metavar="FUNC", help="the plant's functions")
    parser.add_argument("--node", nargs="+", default=list(NODE), metavar="FUNC", help="the node's functions")
    parser.add_argument("--timeout", type=float, default=300.0, help="wall s allowed for the landing")
    args = parser.parse_args(argv)
    for spec in [*args.plant, *args.node]:
        try:
            _resolve(spec)
        except ValueError as exc:
            parser.error(str(exc))
    with tempfile.TemporaryDirectory() as tmp:
        plant, node, summary = land(args, Path(tmp))
    steps = max(int(summary.get("setpoints_sent", 0)), 1)
    print(f"one lockstep landing, profile {args.profile}, telemetry {'on' if args.telemetry else 'off'}: "
          f"{steps} setpoints sent, flight {summary.get('wall_flight_s', float('nan')):.2f} s of wall time")
    print_table("plant", plant, steps)
    print_table("node", node, steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
