"""``mavguide bridge``: publish any MAVLink link on Zenoh.

Taps a MAVLink link (plant_sim's ground-station link, a real autopilot, a MAVProxy
output; ``udpin:`` on a socket no other process can share) and publishes, for one
vehicle, the same keys as the guidance node: ``state``, ``event`` and every raw frame
under ``mavlink/<MESSAGE_NAME>``. The bridge only listens: it sends nothing on the link.
"""
from __future__ import annotations

import sys
import threading

from mavguide.cli.common import (
    ArgumentParser,
    UsageError,
    add_mavlink_argument,
    add_zenoh_arguments,
    fail,
    install_stop_handlers,
    int_range,
    positive_float,
    signing_key,
    zenoh_settings,
)
from mavguide.defaults import VEHICLE_NAME

PROG = "mavguide bridge"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    add_mavlink_argument(parser, None, "the link to tap")
    parser.add_argument("--vehicle", default=VEHICLE_NAME, help="vehicle name in the keys (default %(default)s)")
    parser.add_argument("--sysid", type=int_range(0, 255), default=0,
                        help="MAVLink system id followed, 1-255 (default 0: the first vehicle heard)")
    parser.add_argument("--name", help="bridge name in its liveliness token")
    parser.add_argument("--expect-loggers", type=int_range(0, 1000), default=0, metavar="N",
                        help="wait for N loggers before forwarding (default: 0)")
    parser.add_argument("--wait-timeout", type=positive_float, default=5.0, metavar="S",
                        help="how long to wait for them, seconds (default: %(default)s)")
    parser.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing key: publish only frames signed with it (mavguide keygen)")
    add_zenoh_arguments(parser)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from mavguide.mavlink.monitor import LinkMonitor
    from mavguide.mavlink.signing import SignatureCheck, SigningPolicy
    from mavguide.mavlink.tap import open_tap
    from mavguide.telemetry.network import keys
    from mavguide.telemetry.network.config import ConfigError, build_config
    from mavguide.telemetry.publish.bridge import run_bridge
    from mavguide.telemetry.publish.publisher import TelemetryPublisher

    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        keys.check_chunk(args.vehicle, "--vehicle")
        tm = TelemetryPublisher(args.vehicle, build_config(zenoh_settings(args)), args.expect_loggers,
                                args.wait_timeout, name=args.name, role="bridge")
        key = signing_key(args.signing_key)
        tap = open_tap(args.mavlink)
    except (ConfigError, ValueError, UsageError) as exc:
        return fail(PROG, str(exc))
    try:
        with tm:
            print(f"{PROG}: {args.mavlink} -> mavguide/{args.vehicle}/**", file=sys.stderr, flush=True)
            check = None if key is None else SignatureCheck(SigningPolicy(key))
            frames = run_bridge(tap, tm, LinkMonitor(sysid=args.sysid), stop, check)
            stats = tm.stats
    except ConfigError as exc:
        return fail(PROG, str(exc))
    finally:
        tap.close()
    print(f"{PROG}: {frames} frames, {tap.malformed} malformed dropped, {stats.delivered} messages delivered, "
          f"queue high-water mark {stats.high_water_mark}", file=sys.stderr)
    return 0
