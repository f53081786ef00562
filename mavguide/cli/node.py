"""``mavguide node``: closed-loop Algorithm 1 guidance over MAVLink (offboard).

Exit codes: :data:`mavguide.node.config.EXIT_CODES` (listed in ``--help`` and ``docs/cli.md``).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from mavguide.cli.common import (
    ArgumentParser,
    UsageError,
    add_mavlink_argument,
    add_wind_model_argument,
    add_zenoh_arguments,
    fail,
    float_range,
    int_range,
    positive_float,
    read_json_file,
    signing_key,
    zenoh_settings,
)
from mavguide.defaults import (
    ACK_TIMEOUT,
    BLIND_TIMEOUT,
    CONNECT_TIMEOUT,
    DISTURBANCE_WALK,
    FREEZE_TGO,
    LANDING_SPEED,
    MAX_TOUCHDOWN_DISTANCE,
    MAX_TOUCHDOWN_DRIFT,
    MAX_TOUCHDOWN_SPEED,
    NODE_MAVLINK,
    OBSERVER_GAIN,
    OFFBOARD_LINK_ID,
    REPLAN_RATE,
    SETPOINT_RATE,
    SILENCE_TIMEOUT,
    TARGET_POSITION,
    TARGET_VELOCITY,
    TERMINAL_HEIGHT,
    VEHICLE_NAME,
    VEHICLE_TYPE,
    VEHICLE_TYPES,
)

PROG = "mavguide node"
ESTIMATORS = ("auto", "kalman", "observer")
#: Noise floor of a Kalman filter asked for on exact sensors (m, m/s).
MIN_SIGMA = 1e-3

#: Positions and speeds a target can sensibly hold (m, m/s): beyond them MAVLink's float fields
#: and the physics models stop meaning anything.
MAX_TARGET_DISTANCE = 1e6
MAX_TARGET_SPEED = 1e4


def build_parser() -> ArgumentParser:
    from mavguide.node.exits import EXIT_CODES

    codes = "; ".join(f"{code} {text}" for code, text in EXIT_CODES.items())
    p = ArgumentParser(prog=PROG, description="Closed-loop Algorithm 1 guidance over MAVLink (offboard).",
                       epilog=f"exit codes: {codes}")
    add_mavlink_argument(p, NODE_MAVLINK)
    p.add_argument("--sysid", type=int_range(0, 255), default=0,
                   help="the vehicle's system id (default 0: the first vehicle that completes the handshake)")
    p.add_argument("--compid", type=int_range(0, 255), default=0,
                   help="its autopilot component id (default 0: the one whose heartbeat comes first)")
    p.add_argument("--rate", type=float_range(1.0, 1000.0), default=SETPOINT_RATE,
                   help="setpoint rate, Hz (default %(default)s)")
    p.add_argument("--replan-rate", type=float_range(0.1, 1000.0), default=REPLAN_RATE,
                   help="replans per second of sim time (default %(default)s)")
    p.add_argument("--freeze-tgo", type=float_range(0.0, 60.0), default=FREEZE_TGO,
                   help="stop replanning below this time to go, s (default %(default)s)")
    p.add_argument("--oracle-wind", type=Path, help="gust profile JSON known to the guidance (as in the paper)")
    add_wind_model_argument(p, "how the guidance believes the gusts enter the drag")
    position = float_range(-MAX_TARGET_DISTANCE, MAX_TARGET_DISTANCE)
    speed = float_range(-MAX_TARGET_SPEED, MAX_TARGET_SPEED)
    p.add_argument("--rf", nargs=3, type=position, default=list(TARGET_POSITION), metavar=("X", "Y", "Z"),
                   help="target position ENU, m (default %(default)s)")
    p.add_argument("--vf", nargs=3, type=speed, default=list(TARGET_VELOCITY), metavar=("VX", "VY", "VZ"),
                   help="target velocity ENU, m/s (default %(default)s)")
    p.add_argument("--connect-timeout", type=float_range(0.1, 3600.0), default=CONNECT_TIMEOUT,
                   help="s to wait for the vehicle's heartbeat and state (default %(default)s)")
    p.add_argument("--ack-timeout", type=float_range(0.01, 60.0), default=ACK_TIMEOUT,
                   help="s to wait for each COMMAND_ACK (default %(default)s)")
    p.add_argument("--silence-timeout", type=float_range(0.1, 3600.0), default=SILENCE_TIMEOUT,
                   help="give up after this many s without a message (default %(default)s)")
    p.add_argument("--blind-timeout", type=float_range(0.01, 60.0), default=BLIND_TIMEOUT,
                   help="stop sending setpoints after this many s without hearing the vehicle, so its "
                        "setpoint-loss failsafe can act; keep it below that timeout (default %(default)s)")
    bounds = p.add_argument_group("landing bounds (what counts as landed, not crashed)")
    bounds.add_argument("--max-touchdown-speed", type=float_range(0.0, 1e4, open_low=True),
                        default=MAX_TOUCHDOWN_SPEED,
                        help="vertical speed at touchdown, m/s (default %(default)s)")
    bounds.add_argument("--max-touchdown-drift", type=float_range(0.0, 1e4, open_low=True),
                        default=MAX_TOUCHDOWN_DRIFT,
                        help="horizontal speed at touchdown, m/s (default %(default)s)")
    bounds.add_argument("--max-touchdown-distance", type=float_range(0.0, 1e6, open_low=True),
                        default=MAX_TOUCHDOWN_DISTANCE,
                        help="horizontal distance from the target at touchdown, m (default %(default)s)")
    p.add_argument("--observer-gain", type=float_range(0.0, 1.0), default=OBSERVER_GAIN,
                   help="disturbance observer gain in [0, 1]; 0 turns it off (default %(default)s)")
    known = p.add_argument_group("what the guidance knows of the vehicle (docs/plant_sim.md: profiles)")
    known.add_argument("--profile", metavar="NAME|FILE", default="ideal",
                       help="the vehicle's nominal profile (a preset or a JSON file, as plant-sim takes): its "
                            "sensor noise and delay, engine lag, delay and thrust bounds; not its unknown "
                            "errors (default ideal)")
    known.add_argument("--estimator", choices=ESTIMATORS, default="auto",
                       help="kalman: the Kalman filter over (r, v, d); observer: exact state and the "
                            "disturbance observer; auto: kalman when the profile's sensors are noisy "
                            "(default %(default)s)")
    known.add_argument("--disturbance-walk", type=float_range(0.0, 100.0, open_low=True),
                       default=DISTURBANCE_WALK,
                       help="how fast the filter lets the unknown acceleration change, m/s^2/sqrt(s) "
                            "(default %(default)s)")
    px4 = p.add_argument_group("standard MAVLink vehicles (PX4; docs/px4.md)")
    px4.add_argument("--vehicle-type", choices=VEHICLE_TYPES, default=VEHICLE_TYPE,
                     help="plant_sim: its scen_t/sp_ms stamps; px4: standard MAVLink alone (TIMESYNC, landed_state, "
                          "auto-disarm); auto: px4 unless the vehicle stamps scen_t (default %(default)s)")
    px4.add_argument("--start", nargs=3, type=position, metavar=("X", "Y", "Z"),
                     help="a standard vehicle on the ground first climbs to this point, ENU m from the pad, "
                          "and lands from its hover there")
    px4.add_argument("--terminal-height", type=float_range(0.1, 100.0), default=TERMINAL_HEIGHT,
                     help="a standard vehicle's plans end this high above the pad, m; then a velocity descent "
                          "(default %(default)s)")
    px4.add_argument("--landing-speed", type=float_range(0.3, 3.0), default=LANDING_SPEED,
                     help="its velocity descent, m/s down: above PX4's land detector threshold (0.9 x "
                          "MPC_LAND_CRWL = 0.27 m/s) (default %(default)s)")
    p.add_argument("--take-back", action="store_true",
                   help="take a vehicle that left offboard in flight (its setpoint-loss failsafe after a lost "
                        "link) back into offboard once it is heard again, and replan; without it, leaving "
                        "offboard (also a pilot's or ground station's mode change) ends the flight, exit 5")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (mavguide keygen): sign everything sent and take only frames "
                        "signed with it, on the vehicle's link id")
    p.add_argument("--vehicle-link-id", type=int_range(0, 255), default=OFFBOARD_LINK_ID,
                   help="with --signing-key: the signing link id the vehicle signs this link's frames with "
                        "(its channel; plant-sim's offboard link: %(default)s); frames it signed for another "
                        "link are refused")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    t = add_zenoh_arguments(p, what="telemetry")
    t.add_argument("--vehicle", default=VEHICLE_NAME,
                   help="vehicle name in the keys mavguide/<vehicle>/... (default %(default)s)")
    t.add_argument("--no-telemetry", action="store_true", help="do not publish on Zenoh")
    t.add_argument("--expect-loggers", type=int_range(0, 1000), default=0,
                   help="wait for this many loggers before flying (default 0)")
    t.add_argument("--logger-timeout", type=positive_float, default=5.0, help="s to wait for them (default 5)")
    return p


def config_from_args(args):
    """The node's configuration from the parsed flags; raises UsageError with a one-line reason."""
    from mavguide.guidance.closed_loop.law import GuidanceSettings
    from mavguide.model.gusts import GustProfile
    from mavguide.node.config import LandingBounds, NodeConfig

    oracle = None
    if args.oracle_wind is not None:
        try:
            oracle = GustProfile.from_dict(read_json_file(args.oracle_wind, "--oracle-wind"))
        except ValueError as exc:
            raise UsageError(f"--oracle-wind: {exc}") from None
    from plant_sim.profile import nominal_vehicle

    estimator, engine = known_vehicle(args)
    guidance = GuidanceSettings(rf=tuple(args.rf), vf=tuple(args.vf), replan_rate=args.replan_rate,
                                freeze_tgo=args.freeze_tgo, observer_gain=args.observer_gain,
                                estimator=estimator, engine=engine)
    bounds = LandingBounds(max_vertical_speed=args.max_touchdown_speed,
                           max_horizontal_speed=args.max_touchdown_drift, max_distance=args.max_touchdown_distance)
    try:
        return NodeConfig(mavlink=args.mavlink, rate=args.rate, guidance=guidance, oracle_wind=oracle,
                          wind_model=args.wind_model,
                          sysid=args.sysid, compid=args.compid, bounds=bounds,
                          connect_timeout=args.connect_timeout, ack_timeout=args.ack_timeout,
                          silence_timeout=args.silence_timeout, blind_timeout=args.blind_timeout,
                          signing_key=signing_key(args.signing_key), vehicle_link_id=args.vehicle_link_id,
                          vehicle=nominal_vehicle(args.profile),
                          vehicle_type=args.vehicle_type, start=None if args.start is None else tuple(args.start),
                          terminal_height=args.terminal_height, landing_speed=args.landing_speed,
                          take_back=args.take_back)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def known_vehicle(args):
    """The estimator and engine settings the profile's nominal figures give; UsageError if bad."""
    from plant_sim.profile import PRESETS, ProfileError, profile_from_dict

    try:
        if args.profile in PRESETS:
            profile = PRESETS[args.profile]
        else:
            profile = profile_from_dict(read_json_file(args.profile, "--profile"))
    except (ProfileError, ValueError) as exc:
        raise UsageError(f"--profile {args.profile}: {exc}") from None
    return guidance_knowledge(profile, args.estimator, args.disturbance_walk)


def guidance_knowledge(profile, estimator: str = "auto", disturbance_walk: float | None = None):
    """``(EstimatorSettings or None, EngineSettings)`` from a profile's nominal figures: its sensor
    noise and delay, engine lag, delay and bounds (never its errors). ``estimator``: auto
    (the filter when the sensors are noisy), kalman or observer."""
    from mavguide.guidance.closed_loop.engine import EngineSettings
    from mavguide.guidance.closed_loop.estimator import EstimatorSettings

    engine = EngineSettings(lag=profile.thrust_lag_ms / 1000.0, delay=profile.thrust_delay_ms / 1000.0,
                            thrust_min=profile.thrust_min, thrust_max=profile.thrust_max,
                            tilt_max_deg=profile.tilt_max_deg)
    noisy = profile.sigma_r > 0.0 or profile.sigma_v > 0.0
    if estimator == "observer" or (estimator == "auto" and not noisy):
        return None, engine
    walk = DISTURBANCE_WALK if disturbance_walk is None else disturbance_walk
    return EstimatorSettings(sigma_r=max(profile.sigma_r, MIN_SIGMA), sigma_v=max(profile.sigma_v, MIN_SIGMA),
                             delay=profile.sensor_delay_ms / 1000.0, disturbance_walk=walk), engine


def main(argv: list[str], ready=None) -> int:
    """``ready``: called once the MAVLink link is bound (:func:`mavguide.node.run.run_node`)."""
    args = build_parser().parse_args(argv)
    try:
        config = config_from_args(args)
    except UsageError as exc:
        return fail(PROG, str(exc))
    from mavguide.node.exits import NodeError
    from mavguide.node.flight import exit_code
    from mavguide.node.run import run_node

    log = (lambda _t: None) if args.quiet else None
    try:
        publisher = None if args.no_telemetry else _open_publisher(args)
    except ValueError as exc:  # a bad Zenoh configuration (ConfigError)
        return fail(PROG, str(exc))
    try:
        summary = run_node(config, publisher=publisher, log=log, ready=ready)
    except NodeError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        if args.json:
            print(json.dumps({"event": "summary", "landed": False, "outcome": "not landed", "error": str(exc),
                              "exit_code": exc.code}))
        return exc.code
    finally:
        if publisher is not None:
            publisher.close()
    if publisher is not None:
        summary["telemetry_queue_high_water"] = publisher.stats.high_water_mark
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        _print_summary(summary)
    return exit_code(summary)


def _open_publisher(args):
    """The Zenoh publisher, open, after waiting for the expected loggers."""
    from mavguide.telemetry.network.config import build_config
    from mavguide.telemetry.publish.publisher import TelemetryPublisher

    publisher = TelemetryPublisher(args.vehicle, build_config(zenoh_settings(args)),
                                   expect_loggers=args.expect_loggers, wait_timeout=args.logger_timeout)
    if not publisher.open():
        cause = f" ({publisher.loggers_problem})" if publisher.loggers_problem else ""
        print(f"{PROG}: warning: {args.expect_loggers} logger(s) expected, not seen within "
              f"{args.logger_timeout:g} s; flying anyway{cause}", file=sys.stderr)
    return publisher


def _print_summary(summary: dict) -> None:
    def fmt(x):
        return f"{x:.6g}" if isinstance(x, float) and math.isfinite(x) else str(x)

    for key, value in summary.items():
        print(f"{key:<24} {fmt(value)}")
