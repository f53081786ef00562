"""``mavguide link-proxy``: a faulty UDP link between the guidance node and a vehicle.

The vehicle (plant-sim ``--offboard``) sends to ``--vehicle-side``; the proxy forwards
to the node at ``--node`` (``mavguide node --connect udpin:HOST:PORT``) and back.
Each impairment flag sets both directions; its ``-up`` (node -> vehicle) and
``-down`` (vehicle -> node) forms override one. Times are wall-clock: a sim-time
delay D at ``plant-sim --speedup K`` is ``--delay-ms D/K``.

It relays only between the two ends: up, datagrams from ``--node``; down, from the
vehicle, whose address is ``--vehicle`` or else learned once, from the first valid
MAVLink datagram of ``--vehicle-sysid``. Datagrams from anyone else are dropped and
counted (``foreign``).

Runs until SIGINT/SIGTERM or ``--duration``; then prints the counters of both
directions as one JSON line on stdout. Bad flags: one line on stderr, exit 2.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from dataclasses import asdict
from typing import TYPE_CHECKING

from mavguide.cli.common import ArgumentParser, fail, finite_float, float_range, host_port, int_range, seed_type
from mavguide.defaults import OFFBOARD_PORT, VEHICLE_SYSID

if TYPE_CHECKING:
    from mavguide.link_proxy import Impairments

PROG = "mavguide link-proxy"
# flag -> (Impairments field, argparse type, help)
_PER_DIRECTION = {
    "delay-ms": ("delay_ms", "milliseconds", "fixed one-way delay, ms (default 0)"),
    "jitter-ms": ("jitter_ms", "milliseconds", "extra random delay on top, ms (default 0)"),
    "loss": ("loss", "probability", "probability a datagram is lost (default 0)"),
    "dup": ("duplicate", "probability", "probability a datagram is sent twice (default 0)"),
    "reorder": ("reorder", "probability", "probability a datagram is held back by --reorder-ms (default 0)"),
    "reorder-ms": ("reorder_ms", "milliseconds", "hold-back of a reordered datagram, ms (default 10)"),
    "garbage-rate": ("garbage_rate", "rate", "random-byte datagrams per second injected (default 0)"),
}


TYPES = {"probability": float_range(0.0, 1.0), "milliseconds": float_range(0.0, 60_000.0),
         "rate": float_range(0.0, 10_000.0)}


def _bindable(text: str) -> tuple[str, int]:
    """``HOST:PORT`` where port 0 (an ephemeral port) is allowed."""
    return host_port(text, allow_zero=True)


def window(text: str) -> tuple[float, float]:
    """``START:DURATION`` (s since the proxy started) -> a blackout window."""
    start, sep, duration = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected START:DURATION in seconds, got {text!r}")
    values = []
    for part in (start, duration):
        value = finite_float(part)
        if value < 0.0:
            raise argparse.ArgumentTypeError(f"blackout start and duration must be >= 0: {text!r}")
        values.append(value)
    return values[0], values[1]


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="A faulty UDP link between the guidance node and a vehicle.")
    p.add_argument("--vehicle-side", type=_bindable, default=("127.0.0.1", OFFBOARD_PORT), metavar="HOST:PORT",
                   help="where the vehicle sends (bound here; default 127.0.0.1:14540)")
    p.add_argument("--node", type=_bindable, required=True, metavar="HOST:PORT", help="where the node listens")
    p.add_argument("--vehicle", type=host_port, default=None, metavar="HOST:PORT",
                   help="the vehicle's own address (plant-sim --offboard-local-port); default: learned from "
                        "its first valid MAVLink datagram")
    p.add_argument("--vehicle-sysid", type=int_range(1, 255), default=VEHICLE_SYSID, metavar="N",
                   help="system id of the vehicle whose frames teach its address (default %(default)s)")
    p.add_argument("--node-side", type=_bindable, default=("127.0.0.1", 0), metavar="HOST:PORT",
                   help="local address the node hears the proxy from (default 127.0.0.1:0, ephemeral)")
    for flag, (_, kind, text) in _PER_DIRECTION.items():
        p.add_argument(f"--{flag}", type=TYPES[kind], metavar="X", help=f"{text}; both directions")
        for direction in ("up", "down"):
            p.add_argument(f"--{flag}-{direction}", type=TYPES[kind], metavar="X", help=argparse.SUPPRESS)
    p.add_argument("--jitter", choices=("uniform", "normal"), default="uniform",
                   help="jitter distribution: uniform in [0, J] or |N(0, J)| (default uniform)")
    p.add_argument("--blackout", type=window, action="append", default=[], metavar="START:DUR",
                   help="drop everything in this window, s since start (repeatable; -up/-down forms too)")
    for direction in ("up", "down"):
        p.add_argument(f"--blackout-{direction}", type=window, action="append", default=[], help=argparse.SUPPRESS)
    p.add_argument("--seed", type=seed_type, default=0, help="seed of every random choice, >= 0 (default 0)")
    p.add_argument("--max-queue", type=int_range(1, 1_000_000), default=10_000, metavar="N",
                   help="datagrams in flight at most")
    p.add_argument("--duration", type=float_range(0.0, 1e7), default=0.0, metavar="S",
                   help="stop after S wall seconds (default 0: until SIGINT/SIGTERM)")
    p.add_argument("--quiet", action="store_true", help="no start line on stderr")
    p.epilog = ("Every impairment flag also has -up (node -> vehicle) and -down (vehicle -> node) forms, "
                "e.g. --loss-up 0.05 --delay-ms-down 20.")
    return p


def impairments(args, direction: str) -> Impairments:
    """The Impairments of one direction: its own flag, else the shared one, else the default."""
    from mavguide.link_proxy import Impairments

    values = {}
    for flag, (name, _, _) in _PER_DIRECTION.items():
        attr = flag.replace("-", "_")
        own, shared = getattr(args, f"{attr}_{direction}"), getattr(args, attr)
        if own is not None or shared is not None:
            values[name] = own if own is not None else shared
    blackouts = tuple(args.blackout) + tuple(getattr(args, f"blackout_{direction}"))
    return Impairments(jitter=args.jitter, blackouts=blackouts, **values)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    from mavguide.link_proxy import FaultyLink

    try:
        up, down = impairments(args, "up"), impairments(args, "down")
        link = FaultyLink(args.node, up=up, down=down, seed=args.seed, vehicle_side=args.vehicle_side,
                          node_side=args.node_side, max_queue=args.max_queue, vehicle=args.vehicle,
                          vehicle_sysid=args.vehicle_sysid)
    except ValueError as exc:
        return fail(PROG, str(exc))
    except OSError as exc:
        return fail(PROG, f"cannot bind {args.vehicle_side[0]}:{args.vehicle_side[1]} or "
                          f"{args.node_side[0]}:{args.node_side[1]}: {exc.strerror or exc}")
    stop = threading.Event()
    previous = _on_signals(lambda *_: stop.set())
    try:
        with link:
            if not args.quiet:
                vs, ns = link.vehicle_side_address, link.node_side_address
                print(f"{PROG}: vehicle side {vs[0]}:{vs[1]}, node side {ns[0]}:{ns[1]} -> node "
                      f"{args.node[0]}:{args.node[1]}", file=sys.stderr, flush=True)
            stop.wait(args.duration or None)
    finally:
        _on_signals(previous)
    stats = link.stats()
    foreign = stats["up"].foreign + stats["down"].foreign
    if foreign and not args.quiet:
        print(f"{PROG}: dropped {stats['down'].foreign} datagrams on the vehicle side not from the vehicle "
              f"and {stats['up'].foreign} on the node side not from the node", file=sys.stderr)
    print(json.dumps({name: asdict(c) for name, c in stats.items()}), flush=True)
    return 0


def _on_signals(handler):
    """Install ``handler`` (one callable or a dict per signal) for SIGINT and SIGTERM;
    return the previous handlers."""
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler[sig] if isinstance(handler, dict) else handler)
    return previous


if __name__ == "__main__":
    sys.exit(main())
