"""Property-based: no input makes a traceback, a hang, or a change of state it was refused for.

Hypothesis throws at the parts random command lines (every command's parser and
its validation), random MAVLink frames with random field values (the plant's
message handlers, the node's view of the vehicle), and random bytes (both parsers).
Accepted plant configurations are also run through every message the plant sends,
so a value the CLI lets through can never crash the packing of a MAVLink field.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavguide.cli import bridge, demo, experiment, log, node, plan, plant, router
from mavguide.cli.common import UsageError
from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.vocabulary import FRAME_LOCAL_NED, TYPE_MASK_ACCEL
from mavguide.node.link import NodeLink
from mavguide.node.view import VehicleView
from plant_sim.config import PlantConfig
from plant_sim.links import UdpLink
from plant_sim.profile import FIELDS, ProfileError, profile_from_dict
from plant_sim.routing import Origin
from plant_sim.vehicle import MAX_ALTITUDE, PlantVehicle, StartError

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e39", "-1e39", "1e308", "3e38", "0", "-0", "", "x", "2**200"]),
)

PARSERS = {"plan": plan, "node": node, "plant-sim": plant, "bridge": bridge, "log": log, "router": router,
           "experiment": experiment, "demo": demo}


def _options(module) -> list[str]:
    parser = module.build_parser()
    return sorted(s for action in parser._actions for s in action.option_strings if s not in ("-h", "--help"))


def _argv(module):
    opts = _options(module)
    token = st.one_of(st.sampled_from(opts), NUMBERS, st.sampled_from(["none", "uni", "any", "/nonexistent"]))
    return st.lists(token, max_size=8)


def _parse_and_validate(name: str, argv: list[str]) -> None:
    """What each command does with its flags before it touches a socket or a file."""
    module = PARSERS[name]
    if name == "plant-sim":
        try:
            config, _ = plant.parse_config(argv)
        except UsageError:
            return
        _pack_every_plant_message(config)
        return
    try:
        args = module.build_parser().parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2
        return
    if name == "node":
        try:
            node.config_from_args(args)
        except UsageError:
            pass
    if name == "experiment":
        from mavguide.cli.experiment import resolve_settings

        try:
            resolve_settings(args)
        except Exception as exc:  # the experiment's own usage error type
            assert "Error" in type(exc).__name__ and "Traceback" not in str(exc)


def _pack_every_plant_message(config) -> None:
    try:
        vehicle = PlantVehicle(config)
        vehicle.kernels.wait()
    except StartError:  # a refusal of the profile and initial state: one line, exit 2
        return
    encoder = mavlink.MAVLink(None, 1, 1)
    vehicle.start(0.0)
    origin = Origin("gcs", ("127.0.0.1", 9), (255, 190))
    vehicle.handle(mavlink.MAVLink_param_request_list_message(1, 1), origin, 0.0)
    for out in vehicle.drain():
        out.msg.pack(encoder)


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_random_command_lines_give_a_usage_error_or_a_valid_configuration(name):
    @FAST
    @given(_argv(PARSERS[name]))
    def check(argv):
        _parse_and_validate(name, argv)

    check()


# ---------------------------------------------------------------------- vehicle profiles
def _field_value(spec):
    """A value of the field's accepted range, its ends (and the smallest float above an open end) often."""
    low = math.nextafter(spec.low, math.inf) if spec.open_low else spec.low
    return st.one_of(st.sampled_from([low, spec.high]), st.floats(low, spec.high))


@st.composite
def extreme_flights(draw):
    """A profile of any accepted fields and an initial state anywhere the command line takes."""
    fields = {spec.name: draw(_field_value(spec)) for spec in FIELDS if draw(st.booleans())}
    r0 = (draw(st.floats(-1e6, 1e6)), draw(st.floats(-1e6, 1e6)),
          draw(st.one_of(st.sampled_from([1e-3, MAX_ALTITUDE]), st.floats(1e-3, MAX_ALTITUDE))))
    v0 = tuple(draw(st.one_of(st.sampled_from([-1e4, 0.0, 1e4]), st.floats(-1e4, 1e4))) for _ in range(3))
    return fields, r0, v0


def _setpoint(ms: int, a_ned):
    return mavlink.MAVLink_set_position_target_local_ned_message(
        ms, 1, 1, FRAME_LOCAL_NED, TYPE_MASK_ACCEL, 0, 0, 0, 0, 0, 0, *map(float, a_ned), 0, 0)


def _command(command: int, *params: float):
    return mavlink.MAVLink_command_long_message(1, 1, command, 0, *params, *[0.0] * (7 - len(params)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(extreme_flights())
def test_every_accepted_profile_flies_or_is_refused_cleanly(flight):
    """A profile in every field's range from any initial state: the plant starts (or refuses it with
    StartError) and flies in offboard, staying finite or losing the vehicle; nothing raises."""
    fields, r0, v0 = flight
    try:
        profile = profile_from_dict(fields)
    except ProfileError:  # the fields' joint rules (thrust_min above thrust_max, a lag below 1 ms)
        return
    try:
        v = PlantVehicle(PlantConfig(lockstep=True, profile=profile, r0=r0, v0=v0))
        v.kernels.wait()
    except StartError:
        return
    origin = Origin("offboard", ("127.0.0.1", 9), (255, 190))
    v.start(0.0)
    for _ in range(3):
        v.handle(_setpoint(v.grid.ms(v.k), (0.0, 0.0, -10.0)), origin, 0.0)
    v.handle(_command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6), origin, 0.0)
    v.handle(_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), origin, 0.0)
    encoder = mavlink.MAVLink(None, 1, 1)
    for j in range(25):
        v.handle(_setpoint(v.grid.ms(v.k), (0.0, 0.0, -10.0)), origin, 1e-4 * (j + 1))
        for out in v.drain():
            out.msg.pack(encoder)
        assert np.all(np.isfinite(v.r)) and np.all(np.isfinite(v.v))
        if v.over:
            break


# ---------------------------------------------------------------------- MAVLink frames
HANDLED = ["SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_REQUEST_LIST",
           "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL", "MISSION_COUNT",
           "FILE_TRANSFER_PROTOCOL", "TIMESYNC", "HEARTBEAT", "LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT",
           "NAMED_VALUE_INT", "EXTENDED_SYS_STATE", "COMMAND_ACK"]


def _value(ftype: str, length: int):
    """Any value the field's wire type can carry (NaN and infinities included)."""
    if ftype == "char":
        return st.binary(max_size=max(length, 1)).map(lambda b: bytes(c % 95 + 32 for c in b))
    if ftype in ("float", "double"):
        one = st.floats(allow_nan=True, allow_infinity=True, width=32 if ftype == "float" else 64)
    else:
        bits = int("".join(c for c in ftype if c.isdigit()))
        signed = not ftype.startswith("uint")
        one = st.integers(-(2 ** (bits - 1)) if signed else 0, 2 ** (bits - 1) - 1 if signed else 2**bits - 1)
    return st.lists(one, min_size=length, max_size=length) if length else one


@st.composite
def messages(draw, names=HANDLED):
    """A message of one of ``names`` with random field values and a random sender."""
    name = draw(st.sampled_from(names))
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    msg = cls(*[draw(_value(ftype, lengths[f])) for f, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True)])
    msg._header = mavlink.MAVLink_header(msg.id, 0, 0, draw(st.integers(0, 255)),
                                         draw(st.sampled_from([1, 7, 255])), draw(st.sampled_from([1, 190])))
    return msg


@pytest.fixture(scope="module")
def vehicle():
    from mavguide.cli.plant import parse_config

    config, _ = parse_config(["--lockstep"])
    v = PlantVehicle(config)
    v.start(0.0)
    return v


@FAST
@given(st.lists(messages(), min_size=1, max_size=10))
def test_random_frames_never_crash_the_plant_and_refusals_change_nothing(vehicle, msgs):
    encoder = mavlink.MAVLink(None, 1, 1)
    origin = Origin("offboard", ("127.0.0.1", 9), (245, 191))
    for msg in msgs:
        params_before = {p.name: p.value for p in vehicle.params}
        vehicle.handle(msg, origin, 1.0)
        for out in vehicle.drain():
            out.msg.pack(encoder)  # whatever it answers fits its fields
        changed = {p.name for p in vehicle.params if p.value != params_before[p.name]}
        if msg.get_type() != "PARAM_SET":
            assert not changed
        for name in changed:  # an accepted PARAM_SET stays finite and in range
            p = vehicle.params.get(name)
            assert math.isfinite(p.value) and p.minimum <= p.value <= p.maximum
        if vehicle.state.setpoint is not None:
            assert np.all(np.isfinite(vehicle.state.setpoint))
    vehicle.integrate(1.0)  # and it still steps
    for out in vehicle.drain():
        out.msg.pack(encoder)


@FAST
@given(st.lists(messages(), min_size=1, max_size=20))
def test_random_frames_never_crash_the_nodes_view_nor_make_its_state_absurd(msgs):
    view = VehicleView()
    for seq, msg in enumerate(msgs):
        view.absorb(msg, seq)
        if view.r_enu is not None:
            assert np.all(np.isfinite(view.r_enu)) and np.all(np.isfinite(view.v_enu))
            assert np.linalg.norm(view.r_enu) <= 1e6 and np.linalg.norm(view.v_enu) <= 1e4


@pytest.fixture(scope="module")
def parsers():
    from conftest import free_port

    links = UdpLink("fuzz", ("127.0.0.1", 9), bind_host="127.0.0.1"), NodeLink(f"udpin:127.0.0.1:{free_port()}",
                                                                               245, 191)
    yield links
    for link in links:
        link.close()


@FAST
@given(data=st.one_of(st.binary(max_size=600), st.lists(messages(), min_size=1, max_size=3).map(
    lambda ms: b"".join(m.pack(mavlink.MAVLink(None, 1, 1)) for m in ms))))
def test_random_bytes_never_crash_either_parser(parsers, data):
    plant_link, node_link = parsers
    assert isinstance(plant_link.parse(data), list)
    assert isinstance(node_link._parse(data, ("127.0.0.1", 9)), list)
