"""``mavguide router``: a router-mode Zenoh session until SIGINT or SIGTERM.

For telemetry across processes on several machines where zenohd is not
installed: run it on one host, and start the other processes with
``--mode client --connect tcp/<that host>:7447``.  ``--connect
tcp/127.0.0.1:7449`` also joins the local loopback peers of the embedded
default (their rendezvous port) to the router's network.
"""
from __future__ import annotations

import sys
import threading

from mavguide.telemetry.config import (ArgumentParser, ConfigError, ZenohSettings, build_config,
                                       config_from_dict, open_session)
from mavguide.telemetry.signals import install_stop_handlers

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def router_config(settings: ZenohSettings):
    """The router's zenoh.Config: the file's, or router mode without multicast."""
    if settings.config_file:
        return build_config(settings)
    cfg = config_from_dict({
        "mode": "router",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": settings.listen or [DEFAULT_LISTEN], "exit_on_failure": True},
        "connect": {"endpoints": settings.connect, "exit_on_failure": False},
    })
    return cfg


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="mavguide router", description=__doc__.split("\n")[0])
    parser.add_argument("--listen", metavar="ENDPOINT", action="append", default=[],
                        help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN})")
    parser.add_argument("--connect", metavar="ENDPOINT", action="append", default=[],
                        help="other router or peer to connect to (repeatable)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="zenoh json5 config file; its mode is forced to router")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    settings = ZenohSettings(config_file=args.zenoh_config, mode="router",
                             connect=list(args.connect), listen=list(args.listen))
    try:
        session = open_session(router_config(settings))
    except ConfigError as exc:
        print(f"mavguide router: {exc}", file=sys.stderr)
        return 2
    try:
        listen = settings.listen or ([DEFAULT_LISTEN] if not settings.config_file else ["(config)"])
        print(f"mavguide router: {session.zid()} listening on {', '.join(listen)}",
              file=sys.stderr, flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    print("mavguide router: stopped", file=sys.stderr)
    return 0
