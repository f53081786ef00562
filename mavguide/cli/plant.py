"""``plant-sim`` / ``python -m plant_sim``: the command line of the simulated vehicle.

Bad flags, values or wind files give one line on stderr and exit code 2. Logs go to
stderr; stdout carries only the touchdown JSON line.
"""
from __future__ import annotations

import argparse
import json
import logging
import socket
import sys

from mavguide.cli.common import finite_float, seed_type
from mavguide.model.gusts import SCENARIOS, GustProfile, generate_gusts
from plant_sim.config import DEFAULT_HOME, DEFAULT_R0, DEFAULT_V0, DEFAULT_RF, DEFAULT_VF, PlantConfig
from plant_sim.vehicle import MAX_ALTITUDE

PROG = "plant-sim"


class UsageError(Exception):
    """A bad command line: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


finite = finite_float  # argparse type shared with the mavguide commands


def positive(text: str) -> float:
    value = finite(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
    return value


def address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(ip, port)``, resolved once at start."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    try:
        info = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    except OSError:
        raise argparse.ArgumentTypeError(f"cannot resolve host {host!r}") from None
    return info[0][4][0], int(port)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Simulated rocket that speaks MAVLink 2 over UDP like a PX4 autopilot.")
    vec = dict(nargs=3, type=finite)
    p.add_argument("--r0", **vec, metavar=("X", "Y", "Z"), default=list(DEFAULT_R0), help="initial position ENU (m)")
    p.add_argument("--v0", **vec, metavar=("VX", "VY", "VZ"), default=list(DEFAULT_V0), help="initial velocity ENU (m/s)")
    wind = p.add_mutually_exclusive_group()
    wind.add_argument("--wind", choices=SCENARIOS, default=None, help="gust scenario (default none)")
    wind.add_argument("--wind-file", metavar="F", help='gust profile JSON {"t": [...], "w": [[wx, wy], ...]}')
    p.add_argument("--seed", type=seed_type, default=0, help="gust seed, >= 0 (default 0)")
    p.add_argument("--write-wind", metavar="F", help="write the gust profile used to F (JSON)")
    p.add_argument("--lockstep", action="store_true", help="advance only on setpoints echoing time_boot_ms")
    p.add_argument("--rate", type=positive, default=50.0, metavar="HZ", help="step rate (default 50)")
    p.add_argument("--speedup", type=positive, default=1.0, metavar="K", help="real-time speed-up (default 1)")
    p.add_argument("--gcs", type=address, default=("127.0.0.1", 14550), metavar="HOST:PORT")
    p.add_argument("--offboard", type=address, default=("127.0.0.1", 14540), metavar="HOST:PORT")
    p.add_argument("--loss-timeout", type=positive, default=1.0, metavar="S",
                   help="setpoint loss failsafe timeout (sim s; wall s in lockstep; default 1.0)")
    p.add_argument("--exit-on-touchdown", action="store_true", help="exit 0 about 0.5 s after touchdown")
    p.add_argument("--rf", **vec, metavar=("X", "Y", "Z"), default=list(DEFAULT_RF), help="target position ENU")
    p.add_argument("--vf", **vec, metavar=("VX", "VY", "VZ"), default=list(DEFAULT_VF), help="target velocity ENU")
    p.add_argument("--home-lat", type=finite, default=DEFAULT_HOME[0], metavar="DEG")
    p.add_argument("--home-lon", type=finite, default=DEFAULT_HOME[1], metavar="DEG")
    p.add_argument("--home-alt", type=finite, default=DEFAULT_HOME[2], metavar="M", help="AMSL (m)")
    p.add_argument("--thrust-limit", type=finite, default=0.0, metavar="A",
                   help="thrust magnitude limit (m/s^2); 0 = unlimited (default)")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging on stderr")
    return p


def load_gusts(args) -> tuple[GustProfile, str]:
    if args.wind_file:
        try:
            with open(args.wind_file, encoding="utf-8") as fh:
                return GustProfile.from_dict(json.load(fh)), "file"
        except OSError as exc:
            raise UsageError(f"wind file {args.wind_file}: {exc.strerror}") from None
        except ValueError as exc:  # JSONDecodeError is a ValueError too
            raise UsageError(f"wind file {args.wind_file}: {exc}") from None
    scenario = args.wind or "none"
    return generate_gusts(scenario, args.seed), scenario


def write_gusts(path: str, gusts: GustProfile) -> None:
    try:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(gusts.to_dict(), fh)
            fh.write("\n")
    except OSError as exc:
        raise UsageError(f"cannot write wind file {path}: {exc.strerror}") from None


def check_ranges(args) -> None:
    if not 0.0 < args.r0[2] <= MAX_ALTITUDE:
        raise UsageError(f"--r0: altitude must be in (0, {MAX_ALTITUDE:g}] m")
    if args.rate > 1000.0:
        raise UsageError("--rate: at most 1000 Hz (time_boot_ms must differ between steps)")
    if not -90.0 <= args.home_lat <= 90.0 or not -180.0 <= args.home_lon <= 180.0:
        raise UsageError("--home-lat/--home-lon out of range")
    if args.thrust_limit < 0.0:
        raise UsageError("--thrust-limit must be >= 0")


def parse_config(argv: list[str]) -> tuple[PlantConfig, int]:
    """Command line -> (config, verbosity); raises UsageError."""
    args = build_parser().parse_args(argv)
    check_ranges(args)
    gusts, label = load_gusts(args)
    if args.write_wind:
        write_gusts(args.write_wind, gusts)
    config = PlantConfig(
        r0=tuple(args.r0), v0=tuple(args.v0), gusts=gusts, wind_label=label, seed=args.seed,
        lockstep=args.lockstep, rate=args.rate, speedup=args.speedup, gcs=args.gcs,
        offboard=args.offboard, loss_timeout=args.loss_timeout, exit_on_touchdown=args.exit_on_touchdown,
        r_f=tuple(args.rf), v_f=tuple(args.vf), home=(args.home_lat, args.home_lon, args.home_alt),
        thrust_limit=args.thrust_limit,
    )
    return config, args.verbose


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        config, verbose = parse_config(argv)
    except UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    level = logging.DEBUG if verbose > 1 else logging.INFO if verbose == 1 else logging.WARNING
    logging.basicConfig(level=level, stream=sys.stderr, format="plant-sim %(levelname)s %(message)s")
    logging.getLogger("plant_sim").setLevel(min(level, logging.INFO))
    from plant_sim.app import PlantApp  # after the flags are checked: a bad flag costs no sockets

    return PlantApp(config).run()


if __name__ == "__main__":
    sys.exit(main())
