"""``mavguide`` command line: one subcommand per module.

Each subcommand lives in its own module exposing ``main(argv) -> int``, so that
the parts of the project can grow without touching this dispatcher.
"""
from __future__ import annotations

import importlib
import sys

SUBCOMMANDS = {
    "plan": ("mavguide.cli.plan", "plan one landing with Algorithm 1 or the reference solver"),
    "node": ("mavguide.cli.node", "closed-loop guidance node over MAVLink"),
    "bridge": ("mavguide.cli.bridge", "publish any MAVLink link on Zenoh"),
    "log": ("mavguide.cli.log", "log Zenoh telemetry to files"),
    "foxglove": ("mavguide.cli.foxglove", "serve the live telemetry to Foxglove (WebSocket)"),
    "router": ("mavguide.cli.router", "run a Zenoh router-mode session"),
    "experiment": ("mavguide.cli.experiment", "reproduce the paper's Section 5 (Monte Carlo)"),
    "campaign": ("mavguide.cli.campaign", "thousands of dispersed SITL landings, on Dask"),
    "demo": ("mavguide.cli.demo", "one full SITL landing: plant, guidance, telemetry, plots"),
    "plant-sim": ("mavguide.cli.plant", "the simulated vehicle (MAVLink 2 over UDP, like PX4 SITL)"),
    "link-proxy": ("mavguide.cli.link_proxy", "a faulty UDP link between the node and a vehicle"),
    "keygen": ("mavguide.cli.keygen", "write a MAVLink 2 signing key"),
    "certs": ("mavguide.cli.certs", "write a CA and certificates for Zenoh TLS/mTLS"),
    "compile": ("mavguide.cli.compile", "compile the kernels a landing uses (make venv runs it)"),
}


def _usage() -> str:
    lines = ["usage: mavguide <command> [options]", "", "commands:"]
    lines += [f"  {name:<12} {text}" for name, (_, text) in SUBCOMMANDS.items()]
    lines += ["", "Run 'mavguide <command> --help' for the options of a command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"mavguide: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name = SUBCOMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"mavguide: command {name!r} is not available in this build", file=sys.stderr)
            return 2
        raise
    try:
        return int(module.main(rest) or 0)
    except KeyboardInterrupt:
        print(f"mavguide {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
