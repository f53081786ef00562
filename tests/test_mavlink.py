"""The MAVLink vocabulary: the PX4 custom-mode codec, the shared constants against
the dialect, LinkMonitor, and that no module hand-types what the dialect names."""
from __future__ import annotations

import inspect
import io
import re
import tokenize
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavguide.mavlink import dialect, px4_modes, vocabulary
from mavguide.mavlink.monitor import LinkMonitor
from mavguide.mavlink.px4_modes import AutoSubMode, MainMode, mode_name

pytestmark = pytest.mark.timeout(30)
REPO = Path(__file__).resolve().parent.parent
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


# ---------------------------------------------------------------- PX4 custom_mode codec
def test_codec_round_trip_every_byte_pair():
    for main in range(256):
        for sub in (0, 1, 3, 127, 128, 255):
            value = px4_modes.encode(main, sub)
            assert px4_modes.decode(value) == (main, sub)
            assert value & 0xFFFF == 0 and 0 <= value < 2**32


def test_codec_layout_is_px4s():
    # px4_custom_mode.h: union { struct { uint16 reserved; uint8 main_mode; uint8 sub_mode; }; uint32 data; }
    assert px4_modes.encode(MainMode.OFFBOARD) == 393216 == px4_modes.OFFBOARD
    assert px4_modes.encode(MainMode.AUTO, AutoSubMode.LOITER) == 50593792 == px4_modes.AUTO_LOITER
    assert px4_modes.decode(int.from_bytes(bytes([0, 0, 4, 6]), "little")) == (MainMode.AUTO, AutoSubMode.LAND)
    assert px4_modes.decode(0xFFFF) == (0, 0)  # the reserved low half is ignored


@pytest.mark.parametrize("main, sub", [(-1, 0), (256, 0), (4, -1), (4, 256)])
def test_codec_refuses_non_bytes(main, sub):
    with pytest.raises(ValueError, match="not in 0..255"):
        px4_modes.encode(main, sub)


def test_mode_tables_are_px4s():
    assert {m.name: m.value for m in MainMode} == {
        "MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7,
        "RATTITUDE": 8}
    assert {m.name: m.value for m in AutoSubMode} == {
        "READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8,
        "PRECLAND": 9}


def test_mode_names_main_and_auto_sub_modes():
    for main in MainMode:
        assert mode_name(CUSTOM, px4_modes.encode(main)) == main.name
    for sub in AutoSubMode:
        assert mode_name(CUSTOM, px4_modes.encode(MainMode.AUTO, sub)) == f"AUTO.{sub.name}"
    # A sub mode means something only under AUTO.
    assert mode_name(CUSTOM, px4_modes.encode(MainMode.POSCTL, 3)) == "POSCTL"


def test_mode_names_unknown_values():
    assert mode_name(CUSTOM, px4_modes.encode(0)) == "CUSTOM_0"
    assert mode_name(CUSTOM, px4_modes.encode(11, 2)) == f"CUSTOM_{px4_modes.encode(11, 2)}"
    assert mode_name(CUSTOM, px4_modes.encode(MainMode.AUTO, 7)) == "AUTO.7"
    assert mode_name(CUSTOM, px4_modes.encode(MainMode.AUTO, 200)) == "AUTO.200"
    assert mode_name(mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, px4_modes.OFFBOARD) == "BASE_128"


def test_is_offboard():
    assert px4_modes.is_offboard(px4_modes.OFFBOARD)
    assert px4_modes.is_offboard(px4_modes.encode(MainMode.OFFBOARD, 9))
    assert not px4_modes.is_offboard(px4_modes.AUTO_LOITER)
    assert not px4_modes.is_offboard(MainMode.OFFBOARD)  # the main mode alone is not a custom_mode


def test_mode_names():
    custom = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mode_name(custom, 6 << 16) == "OFFBOARD"
    assert mode_name(custom, (4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert mode_name(0, 0) == "BASE_0"
    assert mode_name(custom, 99 << 16) == f"CUSTOM_{99 << 16}"


def _msg(msg, sysid=1):
    # A received message knows its source system from the header pack() wrote.
    buf = msg.pack(mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1))
    return mavlink2.MAVLink(None).decode(bytearray(buf))


def test_link_monitor_state_and_events():
    mon = LinkMonitor()
    gcs = _msg(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), sysid=255)
    assert mon.update(gcs, 0.0) == [] and mon.sysid == 0
    hb = _msg(mavlink2.MAVLink_heartbeat_message(9, 0, 1, (4 << 16) | (3 << 24), 3, 3))
    events = [f["event"] for _, f in mon.update(hb, 1.0)]
    assert events == ["connected", "mode"] and mon.sysid == 1
    armed = _msg(mavlink2.MAVLink_heartbeat_message(9, 0, 129, 6 << 16, 4, 3))
    assert [f["event"] for _, f in mon.update(armed, 1.5)] == ["armed", "mode"]
    (topic, state), = mon.update(_msg(mavlink2.MAVLink_local_position_ned_message(
        2500, 10.0, 20.0, -30.0, 1.0, 2.0, -3.0)), 2.0)
    assert topic == "state" and state["t"] == 2.5
    assert state["pos_ned"] == [10.0, 20.0, -30.0] and state["pos_enu"] == [20.0, 10.0, 30.0]
    assert state["vel_enu"] == pytest.approx([2.0, 1.0, 3.0])
    assert state["armed"] is True and state["mode"] == "OFFBOARD"
    in_air = _msg(mavlink2.MAVLink_extended_sys_state_message(0, 2))
    on_ground = _msg(mavlink2.MAVLink_extended_sys_state_message(0, 1))
    assert [f["event"] for _, f in mon.update(in_air, 3.0)] == ["landed_state"]
    assert [f["event"] for _, f in mon.update(on_ground, 4.0)] == ["landed_state", "landed"]
    assert mon.check_timeout(4.0) == []
    assert [f["event"] for _, f in mon.check_timeout(10.0)] == ["disconnected"]


def test_link_monitor_publishes_the_plants_fault_events():
    mon = LinkMonitor(sysid=1)
    start = _msg(mavlink2.MAVLink_statustext_message(2, b"Fault start: motor wrong 0.7"))
    (_, text), (topic, fault) = mon.update(start, 1.0)
    assert text["event"] == "statustext" and topic == "event"
    assert (fault["event"], fault["phase"], fault["fault"]) == ("fault", "start", "motor wrong 0.7")
    end = _msg(mavlink2.MAVLink_statustext_message(5, b"Fault end: gps off 5s"))
    assert [(f["event"], f.get("phase")) for _, f in mon.update(end, 2.0)] == [("statustext", None), ("fault", "end")]
    other = _msg(mavlink2.MAVLink_statustext_message(6, b"Armed"))
    assert [f["event"] for _, f in mon.update(other, 3.0)] == ["statustext"]


# ---------------------------------------------------------------- constants against the dialect
def test_dialect_is_common_mavlink2():
    assert dialect.NAME == "common" and dialect.mavlink is mavlink2
    assert mavlink2.WIRE_PROTOCOL_VERSION == "2.0"


def test_connect_speaks_mavlink2_common():
    conn = dialect.connect("udpin:127.0.0.1:0", 7, 191)
    try:
        assert isinstance(conn.mav, mavlink2.MAVLink)
        assert (conn.mav.srcSystem, conn.mav.srcComponent) == (7, 191)
        frame = conn.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(conn.mav)
        assert frame[0] == mavlink2.PROTOCOL_MARKER_V2
    finally:
        conn.close()


def test_accel_type_mask():
    ignored = {entry.name for value, entry in mavlink2.enums["POSITION_TARGET_TYPEMASK"].items()
               if value & vocabulary.TYPE_MASK_ACCEL and not entry.name.endswith("ENUM_END")}
    fields = ("X", "Y", "Z", "VX", "VY", "VZ", "YAW", "YAW_RATE")
    assert ignored == {f"POSITION_TARGET_TYPEMASK_{f}_IGNORE" for f in fields}
    assert vocabulary.TYPE_MASK_ACCEL == 0x0C3F == 3135
    assert not vocabulary.TYPE_MASK_ACCEL & vocabulary.FORCE_SET


def test_the_facts_the_dialect_has_no_enum_for():
    arm = mavlink2.enums["MAV_CMD"][mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert f"{vocabulary.FORCE_ARM_DISARM}: force" in arm.param[2]
    default = inspect.signature(mavlink2.MAVLink.heartbeat_encode).parameters["mavlink_version"].default
    assert vocabulary.HEARTBEAT_MAVLINK_VERSION == default


def test_enum_names():
    assert vocabulary.enum_names("MAV_LANDED_STATE") == {
        0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


# ---------------------------------------------------------------- nothing hand-typed
#: Numbers that must be spelled with the dialect's names (or the codec), with what they are.
NAMED = {
    vocabulary.TYPE_MASK_ACCEL: "POSITION_TARGET_TYPEMASK_* (accelerations only)",
    mavlink2.POSITION_TARGET_TYPEMASK_FORCE_SET: "POSITION_TARGET_TYPEMASK_FORCE_SET",
    mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE: "POSITION_TARGET_TYPEMASK_YAW_IGNORE",
    mavlink2.MAV_CMD_DO_SET_MODE: "MAV_CMD_DO_SET_MODE",
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: "MAV_CMD_COMPONENT_ARM_DISARM",
    mavlink2.MAV_CMD_GET_HOME_POSITION: "MAV_CMD_GET_HOME_POSITION",
    mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: "MAV_CMD_GET_MESSAGE_INTERVAL",
    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: "MAV_CMD_SET_MESSAGE_INTERVAL",
    mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: "MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES",
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "MAVLINK_MSG_ID_AUTOPILOT_VERSION",
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: "MAVLINK_MSG_ID_HOME_POSITION",
    mavlink2.MAV_FTP_OPCODE_NAK: "MAV_FTP_OPCODE_NAK",
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2: "MAV_PROTOCOL_CAPABILITY_MAVLINK2",
    mavlink2.MAV_SYS_STATUS_GEOFENCE: "MAV_SYS_STATUS_GEOFENCE",
    px4_modes.OFFBOARD: "px4_modes.OFFBOARD",
    px4_modes.AUTO_LOITER: "px4_modes.AUTO_LOITER",
    vocabulary.FORCE_ARM_DISARM: "vocabulary.FORCE_ARM_DISARM",
}
DEFINED_IN = {vocabulary.FORCE_ARM_DISARM: "mavguide/mavlink/vocabulary.py"}
SHIFT = re.compile(r"(<<|>>)\s*(16|24)\b")  # PX4 custom_mode bit twiddling


def _sources():
    for top in ("mavguide", "plant_sim"):
        for path in sorted((REPO / top).rglob("*.py")):
            yield path.relative_to(REPO).as_posix(), path.read_text()


def _int_literals(text):
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.NUMBER and re.fullmatch(r"0[xX][0-9a-fA-F_]+|[0-9_]+", tok.string):
            yield int(tok.string, 0), tok.start[0]


def test_named_values_are_distinct_and_not_trivial():
    assert len(NAMED) == 17 and min(NAMED) > 128


def _speaks_mavlink(text: str) -> bool:
    """A module that builds or reads MAVLink (a 1024 elsewhere is a file count, not a type mask)."""
    return re.search(r"^\s*(from|import)\s+(mavguide\.mavlink|pymavlink)", text, re.M) is not None


def test_no_hand_typed_mavlink_numbers():
    found = [f"{path}:{line}: {value} is {NAMED[value]}"
             for path, text in _sources() if _speaks_mavlink(text) for value, line in _int_literals(text)
             if value in NAMED and DEFINED_IN.get(value) != path]
    assert found == []


def test_custom_mode_bits_only_in_the_codec():
    found = [f"{path}:{n}" for path, text in _sources() if path != "mavguide/mavlink/px4_modes.py"
             for n, line in enumerate(text.splitlines(), 1) if SHIFT.search(line.split("#")[0])]
    assert found == []


def test_one_dialect():
    # Only the dialect module names a dialect or opens a pymavlink connection itself.
    for path, text in _sources():
        if path == "mavguide/mavlink/dialect.py":
            continue
        assert "pymavlink.dialects" not in text and "ardupilotmega" not in text, path
        assert "mavlink_connection(" not in text and "dialect=" not in text, path
