"""``mavguide router``: a router-mode Zenoh session until SIGINT or SIGTERM.

For telemetry across machines where zenohd is not installed: run it on one
host, and start the other processes with ``--zenoh-mode client --zenoh-connect
tcp/<that host>:7447``.
"""
from __future__ import annotations

import sys
import threading

from mavguide.cli.common import ArgumentParser, add_zenoh_arguments, fail, install_stop_handlers, zenoh_settings

PROG = "mavguide router"


def build_parser() -> ArgumentParser:
    from mavguide.defaults import ZENOH_ROUTER_PORT

    parser = ArgumentParser(prog=PROG, description=__doc__.split("\n")[0],
                            epilog=f"--zenoh-listen defaults to tcp/0.0.0.0:{ZENOH_ROUTER_PORT}; "
                                   "a --zenoh-config file's mode is forced to router.")
    add_zenoh_arguments(parser, modes=("router",))
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from mavguide.telemetry.network.config import ROUTER_LISTEN, ConfigError, open_session, router_config

    stop = threading.Event()
    install_stop_handlers(stop)
    settings = zenoh_settings(args, mode="router")
    try:
        session = open_session(router_config(settings))
    except ConfigError as exc:
        return fail(PROG, str(exc))
    try:
        listen = settings.listen or ([ROUTER_LISTEN] if not settings.config_file else ["(config)"])
        print(f"{PROG}: {session.zid()} listening on {', '.join(listen)}", file=sys.stderr, flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    print(f"{PROG}: stopped", file=sys.stderr)
    return 0
