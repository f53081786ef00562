"""``mavguide foxglove``: serve the live Zenoh telemetry to Foxglove over its WebSocket protocol.

Open Foxglove (desktop or https://app.foxglove.dev), "Open connection", Foxglove
WebSocket, ``ws://localhost:8765``: the channels are those of ``mavguide log``'s
MCAP file (see ``docs/telemetry.md``).  At exit it prints a JSON summary on stdout.

A browser page of another site is refused (its Origin header): only clients that
send none (Foxglove desktop, scripts), pages of this machine (localhost,
127.0.0.1, [::1]) and the ``--allow-origin`` origins connect.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading

from mavguide.cli.common import (
    ArgumentParser,
    add_zenoh_arguments,
    fail,
    install_stop_handlers,
    int_range,
    zenoh_settings,
)

PROG = "mavguide foxglove"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument("--key", default="mavguide/**", help="key expression (default: %(default)s)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the WebSocket server listens on (default: %(default)s; "
                             "0.0.0.0 for other machines)")
    parser.add_argument("--port", type=int_range(0, 65535), default=8765, metavar="N",
                        help="WebSocket port, in [0, 65535]; 0: any free port (default: %(default)s)")
    parser.add_argument("--queue", type=int_range(16, 1 << 22), default=65536, metavar="N",
                        help="samples held while the viewer is behind, in [16, 4194304]; beyond "
                             "it the oldest are dropped, the flight is never slowed (default: %(default)s)")
    parser.add_argument("--allow-origin", type=_origin, action="append", default=[], metavar="ORIGIN",
                        help="also let browser pages of ORIGIN connect, e.g. https://app.foxglove.dev "
                             "(repeatable; default: only localhost, 127.0.0.1, [::1] and non-browser clients)")
    add_zenoh_arguments(parser)
    return parser


def _origin(text: str) -> str:
    from mavguide.telemetry.live.origin import normalize_origin

    try:
        return normalize_origin(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from mavguide.telemetry.live.server import LiveOptions, run_live
    from mavguide.telemetry.network.config import ConfigError, build_config

    options = LiveOptions(key=args.key, host=args.host, port=args.port, capacity=args.queue,
                          allow_origins=frozenset(args.allow_origin))
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        stats = run_live(options, build_config(zenoh_settings(args)), stop, lambda url: print(
            f"{PROG}: serving {options.key} on {url}", file=sys.stderr, flush=True))
    except ConfigError as exc:
        return fail(PROG, str(exc))
    print(json.dumps(vars(stats)), flush=True)
    return 0
