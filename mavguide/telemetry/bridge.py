"""``mavguide bridge``: publish any MAVLink link on Zenoh.

Taps a pymavlink connection (plant_sim's ground-station link, a real autopilot,
a MAVProxy output) and publishes, for one vehicle, the same keys as the
guidance node: ``state`` (at each LOCAL_POSITION_NED), ``event`` (connected,
disconnected, armed, disarmed, mode, landed_state, landed, statustext) and
every raw frame under ``mavlink/<MESSAGE_NAME>``.  The bridge only listens: it
sends nothing on the link.
"""
from __future__ import annotations

import sys
import threading
import time

from mavguide.mavlink.dialect import connect
from mavguide.mavlink.monitor import LinkMonitor
from mavguide.telemetry import keys
from mavguide.telemetry.config import (ArgumentParser, ConfigError, add_zenoh_arguments,
                                       config_from_args)
from mavguide.telemetry.signals import install_stop_handlers
from mavguide.telemetry.publisher import TelemetryPublisher


def connect_mavlink(connection: str):
    """Open a pymavlink connection (MAVLink 2, the project's dialect).

    Raises
    ------
    ValueError
        pymavlink cannot open it.
    """
    try:
        return connect(connection, autoreconnect=True)
    except Exception as exc:  # serial, socket and parse errors alike
        raise ValueError(f"cannot open MAVLink connection {connection!r}: {exc}") from None


def run_bridge(conn, tm: TelemetryPublisher, monitor: LinkMonitor, stop: threading.Event) -> int:
    """Forward the link to ``tm`` until ``stop`` is set; return the frames forwarded."""
    frames = 0
    while not stop.is_set():
        msg = conn.recv_match(blocking=True, timeout=0.2)
        wall = time.time()
        if msg is not None and msg.get_type() != "BAD_DATA":
            tm.mavlink(msg.get_type(), msg.get_msgbuf())
            frames += 1
            outputs = monitor.update(msg, wall)
        else:
            outputs = []
        for topic, fields in outputs + monitor.check_timeout(wall):
            tm.publish_json(topic, fields)
    return frames


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="mavguide bridge", description=__doc__.split("\n")[0])
    parser.add_argument("--mavlink", required=True, metavar="CONNECTION",
                        help="pymavlink connection string, e.g. udpin:0.0.0.0:14550")
    parser.add_argument("--vehicle", required=True, help="vehicle name in the keys")
    parser.add_argument("--sysid", type=int, default=0,
                        help="MAVLink system id followed (default: the first vehicle heard)")
    parser.add_argument("--name", help="bridge name in its liveliness token")
    parser.add_argument("--expect-loggers", type=int, default=0, metavar="N",
                        help="wait for N loggers before forwarding (default: 0)")
    parser.add_argument("--wait-timeout", type=float, default=5.0, metavar="S",
                        help="how long to wait for them, seconds (default: %(default)s)")
    add_zenoh_arguments(parser)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        keys.check_chunk(args.vehicle, "--vehicle")
        config = config_from_args(args)
        tm = TelemetryPublisher(args.vehicle, config, args.expect_loggers, args.wait_timeout,
                                name=args.name, role="bridge")
        conn = connect_mavlink(args.mavlink)
    except (ConfigError, ValueError) as exc:
        print(f"mavguide bridge: {exc}", file=sys.stderr)
        return 2
    try:
        with tm:
            print(f"mavguide bridge: {args.mavlink} -> mavguide/{args.vehicle}/**",
                  file=sys.stderr, flush=True)
            frames = run_bridge(conn, tm, LinkMonitor(sysid=args.sysid), stop)
            stats = tm.stats
    except ConfigError as exc:
        print(f"mavguide bridge: {exc}", file=sys.stderr)
        return 2
    finally:
        conn.close()
    print(f"mavguide bridge: {frames} frames, {stats.delivered} messages delivered, "
          f"queue high-water mark {stats.high_water_mark}", file=sys.stderr)
    return 0
