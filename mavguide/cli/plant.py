"""``mavguide plant-sim`` (also ``plant-sim``): the command line of the simulated vehicle.

Bad flags, values or wind files give one line on stderr and exit code 2. Logs go to
stderr; stdout carries only the touchdown JSON line.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import TYPE_CHECKING

from mavguide.cli.common import (
    UsageError,
    add_wind_model_argument,
    float_range,
    host_port,
    int_range,
    read_json_file,
    seed_type,
    signing_key,
)
from mavguide.defaults import (
    AUTOPILOT,
    AUTOPILOTS,
    BIND_HOST,
    DEMO_R0,
    DEMO_V0,
    DISARM_LAND,
    GCS_PORT,
    GUST_SCENARIOS,
    HOME,
    LOCKSTEP_TRIGGERS,
    LOSS_TIMEOUT,
    OFFBOARD_PORT,
    PLANT_RATE,
    PX4_GCS_LOCAL_PORT,
    PX4_OFFBOARD_LOCAL_PORT,
    TARGET_POSITION,
    TARGET_VELOCITY,
    VEHICLE_SYSID,
)
from plant_sim.profile import FIELDS, PRESETS, ProfileError, VehicleProfile, nominal_vehicle, profile_from_dict

if TYPE_CHECKING:
    from mavguide.model.gusts import GustProfile
    from plant_sim.config import PlantConfig

PROG = "mavguide plant-sim"

#: What the MAVLink fields and the models can hold: LOCAL_POSITION_NED and the parameters are
#: float32, GLOBAL_POSITION_INT's altitude is int32 mm, its latitude degE7 (the poles make the
#: east-west scale infinite), and the touchdown errors go out as float32 too.
MAX_DISTANCE = 1e6  # m from the pad, horizontally and for the target
MAX_SPEED = 1e4  # m/s
MAX_HOME_LATITUDE = 85.0  # deg
HOME_ALTITUDE = (-500.0, 1e5)  # m AMSL
MAX_THRUST = 1e4  # m/s^2 (~1000 g)
MAX_TIMEOUT = 3600.0  # s
MAX_INSTANCE = 253  # sysid 1 + I stays a valid autopilot id (1..254)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


finite = float_range()
positive = float_range(0.0, open_low=True)
distance = float_range(-MAX_DISTANCE, MAX_DISTANCE)
speed = float_range(-MAX_SPEED, MAX_SPEED)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Simulated rocket that speaks MAVLink 2 over UDP like a PX4 autopilot.")
    p.add_argument("--r0", nargs=3, type=distance, metavar=("X", "Y", "Z"), default=list(DEMO_R0),
                   help="initial position ENU (m)")
    p.add_argument("--v0", nargs=3, type=speed, metavar=("VX", "VY", "VZ"), default=list(DEMO_V0),
                   help="initial velocity ENU (m/s)")
    wind = p.add_mutually_exclusive_group()
    wind.add_argument("--wind", choices=GUST_SCENARIOS, default=None, help="gust scenario (default none)")
    wind.add_argument("--wind-file", metavar="F", help='gust profile JSON {"t": [...], "w": [[wx, wy], ...]}')
    p.add_argument("--seed", type=seed_type, default=0, help="gust seed, >= 0 (default 0)")
    p.add_argument("--write-wind", metavar="F", help="write the gust profile used to F (JSON)")
    add_wind_model_argument(p, "how the gusts enter the vehicle's drag (the truth)")
    p.add_argument("--lockstep", action="store_true", help="advance only on setpoints echoing time_boot_ms")
    p.add_argument("--rate", type=float_range(0.0, 1000.0, open_low=True), default=PLANT_RATE, metavar="HZ",
                   help="step rate, at most 1000 (default %(default)s)")
    p.add_argument("--speedup", type=float_range(0.0, 1000.0, open_low=True), default=1.0, metavar="K",
                   help="real-time speed-up (default 1)")
    p.add_argument("--gcs", type=host_port, default=None, metavar="HOST:PORT",
                   help=f"where the ground-station link goes (default 127.0.0.1:{GCS_PORT})")
    p.add_argument("--no-gcs", action="store_true",
                   help="no ground-station link, the offboard link alone (a headless run: a campaign's landings)")
    p.add_argument("--offboard", type=host_port, default=None, metavar="HOST:PORT",
                   help=f"where the offboard (companion) link goes (default 127.0.0.1:{OFFBOARD_PORT} + instance)")
    add_identity_arguments(p)
    p.add_argument("--loss-timeout", type=float_range(0.0, MAX_TIMEOUT, open_low=True), default=LOSS_TIMEOUT,
                   metavar="S",
                   help="setpoint loss failsafe timeout (s of both sim and wall time; wall s in lockstep; default 1.0)")
    p.add_argument("--exit-on-touchdown", action="store_true",
                   help="exit 0 about 0.5 s after the vehicle comes to rest (touchdown and its auto-disarm)")
    p.add_argument("--disarm-land", type=float_range(-1.0, 20.0), default=DISARM_LAND, metavar="S",
                   help=f"auto-disarm S s after touchdown, <= 0 never (COM_DISARM_LAND, default {DISARM_LAND:g} "
                        "as PX4)")
    p.add_argument("--standard-only", action="store_true",
                   help="send standard MAVLink only: no NAMED_VALUE scen_t, sp_ms, thr_clip or td_* report "
                        "(lockstep, if asked for, still steps on setpoints)")
    p.add_argument("--rf", nargs=3, type=distance, metavar=("X", "Y", "Z"), default=list(TARGET_POSITION),
                   help="target position ENU")
    p.add_argument("--vf", nargs=3, type=speed, metavar=("VX", "VY", "VZ"), default=list(TARGET_VELOCITY),
                   help="target velocity ENU")
    p.add_argument("--home-lat", type=float_range(-MAX_HOME_LATITUDE, MAX_HOME_LATITUDE), default=HOME[0],
                   metavar="DEG", help=f"within +-{MAX_HOME_LATITUDE:g} deg")
    p.add_argument("--home-lon", type=float_range(-180.0, 180.0), default=HOME[1], metavar="DEG")
    p.add_argument("--home-alt", type=float_range(*HOME_ALTITUDE), default=HOME[2], metavar="M",
                   help=f"AMSL (m), in [{HOME_ALTITUDE[0]:g}, {HOME_ALTITUDE[1]:g}]")
    p.add_argument("--thrust-limit", type=float_range(0.0, MAX_THRUST), default=0.0, metavar="A",
                   help="thrust magnitude limit (m/s^2); 0 = unlimited (default)")
    add_profile_arguments(p)
    p.add_argument("--faults", metavar="FILE",
                   help='fault schedule, a JSON list of {"unit", "type", "at_t" | "at_altitude", "duration"?, '
                        '"parameter"?} (docs/plant_sim.md)')
    p.add_argument("--failure-injection", action="store_true",
                   help="allow MAV_CMD_INJECT_FAILURE from the start (SYS_FAILURE_EN 1; PX4's default is 0)")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging on stderr")
    return p


def add_identity_arguments(p: argparse.ArgumentParser) -> None:
    """Identity, PX4 SITL instance, local sockets and the lockstep trigger."""
    p.add_argument("--autopilot", choices=sorted(AUTOPILOTS), default=AUTOPILOT,
                   help="the autopilot the plant looks like (default %(default)s)")
    p.add_argument("--instance", type=int_range(0, MAX_INSTANCE), default=None, metavar="I",
                   help=f"PX4 SITL instance: sysid 1+I, offboard to {OFFBOARD_PORT}+I, local ports "
                        f"{PX4_GCS_LOCAL_PORT}+I (GCS) and {PX4_OFFBOARD_LOCAL_PORT}+I (offboard)")
    p.add_argument("--bind", type=bind_host, default=BIND_HOST, metavar="HOST",
                   help="local interface of both sockets (default %(default)s)")
    p.add_argument("--gcs-local-port", type=int_range(0, 65535), default=None, metavar="P",
                   help="local UDP port of the ground-station link (default ephemeral, or PX4's with --instance)")
    p.add_argument("--offboard-local-port", type=int_range(0, 65535), default=None, metavar="P",
                   help="local UDP port of the offboard link (default ephemeral, or PX4's with --instance)")
    p.add_argument("--offboard-controller", type=system_component, metavar="SYSID:COMPID",
                   help="the only source whose setpoints are taken (default: the setpoint source at the "
                        "offboard entry)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (mavguide keygen): sign both links and take only signed "
                        "frames, besides a ground station's heartbeat and read-only requests")
    p.add_argument("--lockstep-trigger", choices=LOCKSTEP_TRIGGERS, default=LOCKSTEP_TRIGGERS[0],
                   help="lockstep steps on a setpoint echoing the frame's time_boot_ms (echo, default) "
                        "or on every accepted setpoint (setpoint: for clients that echo nothing)")


def system_component(text: str) -> tuple[int, int]:
    """argparse type: ``SYSID:COMPID``, each 1-255."""
    sysid, sep, compid = text.partition(":")
    try:
        pair = int(sysid), int(compid)
    except ValueError:
        pair = (0, 0)
    if not sep or not all(1 <= x <= 255 for x in pair):
        raise argparse.ArgumentTypeError(f"expected SYSID:COMPID (1-255 each), got {text!r}")
    return pair


def bind_host(text: str) -> str:
    """argparse type: a local IPv4 interface (resolved once)."""
    return host_port(f"{text}:1")[0]


def link_addresses(args) -> dict:
    """Targets, local ports and sysid from ``--instance`` and the explicit flags (they win)."""
    i = args.instance
    local = (lambda base: base + i) if i is not None else (lambda base: 0)
    gcs_local = args.gcs_local_port if args.gcs_local_port is not None else local(PX4_GCS_LOCAL_PORT)
    off_local = args.offboard_local_port if args.offboard_local_port is not None else local(PX4_OFFBOARD_LOCAL_PORT)
    if gcs_local and gcs_local == off_local:
        raise UsageError(f"the two links cannot share local port {gcs_local}")
    if args.no_gcs and (args.gcs or args.gcs_local_port is not None):
        raise UsageError("--no-gcs leaves out the ground-station link: give no --gcs or --gcs-local-port with it")
    return dict(
        gcs=None if args.no_gcs else args.gcs or ("127.0.0.1", GCS_PORT),
        offboard=args.offboard or ("127.0.0.1", OFFBOARD_PORT + (i or 0)),
        gcs_local_port=gcs_local, offboard_local_port=off_local,
        sysid=VEHICLE_SYSID + (i or 0), instance=i or 0,
    )


def add_profile_arguments(p: argparse.ArgumentParser) -> None:
    """``--profile NAME|FILE``, ``--vehicle-seed`` and one flag per profile field (overriding the profile)."""
    group = p.add_argument_group("vehicle profile (imperfections; all off by default, docs/plant_sim.md)")
    group.add_argument("--profile", metavar="NAME|FILE", default="ideal",
                       help=f"a preset ({', '.join(PRESETS)}) or a JSON file of profile fields (default ideal)")
    group.add_argument("--vehicle-seed", type=seed_type, default=None, metavar="S",
                       help="seed of the sensor noise (default: --seed)")
    for spec in FIELDS:
        group.add_argument("--" + spec.name.replace("_", "-"), dest=spec.name, default=None, metavar="X",
                           type=float_range(spec.low, spec.high, open_low=spec.open_low),
                           help=f"{spec.help}, in {'(' if spec.open_low else '['}{spec.low:g}, {spec.high:g}]")


def load_profile(args) -> VehicleProfile:
    """The preset or file of ``--profile``, with the field flags given on top."""
    overrides = {spec.name: getattr(args, spec.name) for spec in FIELDS if getattr(args, spec.name) is not None}
    try:
        if args.profile in PRESETS:
            base = PRESETS[args.profile]
        else:
            base = profile_from_dict(read_json_file(args.profile, "--profile"))
        return profile_from_dict(overrides, base)
    except ProfileError as exc:
        raise UsageError(f"--profile {args.profile}: {exc}") from None


def load_gusts(args) -> tuple[GustProfile, str]:
    from mavguide.model.gusts import GustProfile, generate_gusts

    if args.wind_file:
        data = read_json_file(args.wind_file, "--wind-file")
        try:
            return GustProfile.from_dict(data), "file"
        except ValueError as exc:
            raise UsageError(f"--wind-file {args.wind_file}: {exc}") from None
    scenario = args.wind or "none"
    return generate_gusts(scenario, args.seed), scenario


def write_gusts(path: str, gusts: GustProfile) -> None:
    try:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(gusts.to_dict(), fh)
            fh.write("\n")
    except OSError as exc:
        raise UsageError(f"cannot write wind file {path}: {exc.strerror}") from None


def load_faults(path: str | None) -> tuple:
    if path is None:
        return ()
    from plant_sim.faults import FaultError, parse_schedule

    try:
        return parse_schedule(read_json_file(path, "--faults"))
    except FaultError as exc:
        raise UsageError(f"--faults {path}: {exc}") from None


def check_ranges(args) -> None:
    from plant_sim.vehicle import MAX_ALTITUDE

    if not 0.0 < args.r0[2] <= MAX_ALTITUDE:
        raise UsageError(f"--r0: altitude must be in (0, {MAX_ALTITUDE:g}] m")


def parse_config(argv: list[str]) -> tuple[PlantConfig, int]:
    """Command line -> (config, verbosity); raises UsageError."""
    args = build_parser().parse_args(argv)
    from plant_sim.config import PlantConfig

    check_ranges(args)
    gusts, label = load_gusts(args)
    if args.write_wind:
        write_gusts(args.write_wind, gusts)
    config = PlantConfig(
        r0=tuple(args.r0), v0=tuple(args.v0), gusts=gusts, wind_label=label, seed=args.seed,
        lockstep=args.lockstep, rate=args.rate, speedup=args.speedup, **link_addresses(args),
        autopilot=args.autopilot, bind=args.bind, lockstep_trigger=args.lockstep_trigger,
        loss_timeout=args.loss_timeout, exit_on_touchdown=args.exit_on_touchdown,
        r_f=tuple(args.rf), v_f=tuple(args.vf), home=(args.home_lat, args.home_lon, args.home_alt),
        thrust_limit=args.thrust_limit, wind_model=args.wind_model, profile=load_profile(args),
        vehicle=nominal_vehicle(args.profile),
        vehicle_seed=args.vehicle_seed, signing_key=signing_key(args.signing_key),
        offboard_controller=args.offboard_controller, standard_only=args.standard_only,
        disarm_land=args.disarm_land, faults=load_faults(args.faults), failure_injection=args.failure_injection,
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
    from plant_sim.vehicle import StartError

    try:
        app = PlantApp(config)
    except OSError as exc:  # a local port in use, an address not of this host
        ports = f"{config.gcs_local_port}/{config.offboard_local_port}"
        print(f"{PROG}: error: cannot bind {config.bind} (ports {ports}): {exc.strerror}", file=sys.stderr)
        return 2
    try:
        return app.run()
    except StartError as exc:  # a profile and initial state beyond the truth model, found as the kernels load
        print(f"{PROG}: error: --r0/--v0 and --profile: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
