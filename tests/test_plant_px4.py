"""plant_sim looks like PX4: identity and mode bits, GPS and health, typed parameters, the
connect sequence (PROTOCOL_VERSION, SYSTEM_TIME, AUTOPILOT_VERSION), PX4 SITL instances and
local ports, and the lockstep that steps on every setpoint. Real sockets, real processes."""
from __future__ import annotations

import math
import struct
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator import mavparse
from support.plant import REPO_ROOT, PlantClient, PlantProcess

from mavguide.cli.plant import parse_config
from mavguide.launcher import child_env, free_udp_port
from mavguide.mavlink.protocol_version import ProtocolVersionMessage
from plant_sim.identity import PX4_SENSORS

pytestmark = pytest.mark.timeout(60)

HOLD, OFFBOARD = (4 << 16) | (3 << 24), 6 << 16
M = mavlink2


@pytest.fixture
def launch():
    running = []

    def _launch(*args):
        plant = PlantProcess(list(args))
        off, gcs = PlantClient(plant.offboard_port), PlantClient(plant.gcs_port)
        running.append((plant, off, gcs))
        plant.start()
        off.drain()  # what it sent while it loaded its dynamics
        gcs.drain()
        assert off.recv("HEARTBEAT", 10.0) is not None, plant.stderr()
        assert gcs.recv("HEARTBEAT", 5.0) is not None  # (a udpin client can answer only once it has heard)
        return plant, off, gcs

    yield _launch
    for plant, off, gcs in running:
        plant.stop()
        off.close()
        gcs.close()
        plant._dir.cleanup()


def stream(client, seconds, target=(1, 1)):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        client.setpoint(0, (0.0, 0.0, 0.0), target=target)
        client.collect(0.04)


def test_px4_heartbeat_base_mode_per_mode_and_arming(launch):
    plant, off, gcs = launch()
    hb = gcs.recv("HEARTBEAT", 3.0)
    assert (hb.autopilot, hb.type) == (M.MAV_AUTOPILOT_PX4, M.MAV_TYPE_ROCKET)
    assert (hb.base_mode, hb.custom_mode) == (29, HOLD)  # CUSTOM | AUTO | GUIDED | STABILIZE, as PX4
    # Offboard is refused without a stream, as PX4 refuses it.
    assert off.command(M.MAV_CMD_DO_SET_MODE, 29, 6).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    stream(off, 0.6)
    assert off.command(M.MAV_CMD_DO_SET_MODE, 29, 6).result == M.MAV_RESULT_ACCEPTED
    assert off.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    hb = gcs.recv("HEARTBEAT", 2.0, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert (hb.base_mode, hb.custom_mode) == (157, OFFBOARD)


def test_sys_status_gps_and_home_as_px4(launch):
    plant, off, gcs = launch("--r0", "100", "-50", "9000", "--v0", "-10", "5", "-400")
    msgs = gcs.collect(1.3)
    ss = next(m for m in msgs if m.get_type() == "SYS_STATUS")
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    assert ss.onboard_control_sensors_present == PX4_SENSORS | prearm == ss.onboard_control_sensors_enabled
    assert ss.onboard_control_sensors_health & (PX4_SENSORS | prearm) == PX4_SENSORS | prearm
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE  # no fence, so none breached
    assert not ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_GEOFENCE
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert 4 <= len(gps) <= 8  # 5 Hz
    g = gps[-1]
    same = next(m for m in gpi if m.time_boot_ms * 1000 == g.time_usec)
    assert (g.fix_type, g.satellites_visible) == (M.GPS_FIX_TYPE_3D_FIX, 12)
    assert (g.lat, g.lon, g.alt) == (same.lat, same.lon, same.alt)
    assert g.vel == round((10.0**2 + 5.0**2) ** 0.5 * 100)  # ground speed, cm/s
    assert g.cog == round((360 + math.degrees(math.atan2(-10.0, 5.0))) * 100) % 36000  # course (from north)


def test_typed_parameters_bytewise_int32_and_generic_real32(launch):
    plant, off, gcs = launch("--seed", "123456789", "--wind", "uni")
    gcs.mav.param_request_list_send(1, 1)
    values = {m.param_id: m for m in gcs.collect(1.0, "PARAM_VALUE")}
    as_int = {name: struct.unpack("<i", struct.pack("<f", m.param_value))[0] for name, m in values.items()}
    for name, want in (("SCN_SEED", 123456789), ("SCN_WIND", 1), ("HOME_LAT", 284858330),
                       ("HOME_LON", -805444440), ("MAV_SYS_ID", 1), ("SIM_LOCKSTEP", 0)):
        assert values[name].param_type == M.MAV_PARAM_TYPE_INT32 and as_int[name] == want, name
    assert values["COM_OF_LOSS_T"].param_type == M.MAV_PARAM_TYPE_REAL32
    plant2, off2, gcs2 = launch("--autopilot", "generic", "--seed", "7")
    gcs2.mav.param_request_read_send(1, 1, b"SCN_SEED", -1)
    seed = gcs2.recv("PARAM_VALUE", 2.0)
    assert (seed.param_type, seed.param_value) == (M.MAV_PARAM_TYPE_REAL32, 7.0)


def test_connect_sequence_answers(launch):
    plant, off, gcs = launch("--instance", "0", "--gcs-local-port", "0", "--offboard-local-port", "0")
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 300)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # Without mavguide's dialect current, pymavlink's default ("all") lacks message 300 too: decode it.
    pv = gcs.recv(["PROTOCOL_VERSION", "UNKNOWN_300"], 2.0)
    pv = mavlink2.MAVLink(None).decode(bytearray(pv.get_msgbuf()))
    assert isinstance(pv, ProtocolVersionMessage)
    assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    ver = gcs.recv("AUTOPILOT_VERSION", 2.0)
    caps = ("MAVLINK2", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED", "MISSION_INT", "PARAM_ENCODE_BYTEWISE")
    assert ver.capabilities == sum(getattr(M, f"MAV_PROTOCOL_CAPABILITY_{c}") for c in caps)
    assert ver.uid == 1
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYSTEM_TIME).result == M.MAV_RESULT_ACCEPTED
    st = gcs.recv("SYSTEM_TIME", 2.0)
    assert abs(st.time_unix_usec / 1e6 - time.time()) < 5.0 and st.time_boot_ms % 20 == 0
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_RAW_INT).result == M.MAV_RESULT_ACCEPTED
    assert gcs.recv("GPS_RAW_INT", 2.0) is not None
    # Not messages the plant has: DENIED (QGC then goes on without them).
    for mid in (395, 397, 435):  # COMPONENT_INFORMATION, COMPONENT_METADATA, AVAILABLE_MODES
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, mid).result == M.MAV_RESULT_DENIED, mid
    times = [m for m in gcs.collect(2.2, "SYSTEM_TIME")]
    assert 1 <= len(times) <= 3  # the 1 Hz stream


def test_protocol_version_class_is_what_mavgen_makes(tmp_path):
    xml = tmp_path / "pv.xml"
    xml.write_text("""<?xml version="1.0"?><mavlink><version>3</version><messages>
<message id="300" name="PROTOCOL_VERSION"><description>x</description>
<field type="uint16_t" name="version">x</field><field type="uint16_t" name="min_version">x</field>
<field type="uint16_t" name="max_version">x</field><field type="uint8_t[8]" name="spec_version_hash">x</field>
<field type="uint8_t[8]" name="library_version_hash">x</field></message></messages></mavlink>""")
    msg = mavparse.MAVXML(str(xml), mavparse.PROTOCOL_2_0).message[0]
    assert msg.crc_extra == ProtocolVersionMessage.crc_extra
    assert [f.name for f in msg.ordered_fields] == ProtocolVersionMessage.ordered_fieldnames
    assert msg.wire_length == ProtocolVersionMessage.unpacker.size


def test_instance_follows_px4_sitl_convention():
    cfg, _ = parse_config(["--instance", "3"])
    assert (cfg.sysid, cfg.instance) == (4, 3)
    assert cfg.offboard == ("127.0.0.1", 14543) and cfg.gcs == ("127.0.0.1", 14550)
    assert (cfg.gcs_local_port, cfg.offboard_local_port) == (18573, 14583)
    cfg, _ = parse_config(["--instance", "3", "--offboard", "127.0.0.1:9000", "--gcs-local-port", "0"])
    assert cfg.offboard == ("127.0.0.1", 9000) and cfg.gcs_local_port == 0 and cfg.bind == "127.0.0.1"
    default, _ = parse_config([])
    assert (default.sysid, default.gcs_local_port, default.offboard_local_port) == (1, 0, 0)


def test_an_instance_answers_only_to_its_system_id(launch):
    plant, off, gcs = launch("--instance", "2", "--gcs-local-port", "0", "--offboard-local-port", "0")
    hb = off.recv("HEARTBEAT", 2.0)
    assert hb.get_srcSystem() == 3
    assert off.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target=(1, 1),
                       timeout=0.5) is None  # for vehicle 1: not ours
    assert off.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target=(3, 1)).result == 0
    assert off.recv("AUTOPILOT_VERSION", 2.0).uid == 3
    stream(off, 0.6, target=(1, 1))  # setpoints for another vehicle are refused
    assert off.command(M.MAV_CMD_DO_SET_MODE, 29, 6, target=(3, 1)).result == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_local_ports_and_bind(tmp_path):
    gcs_local, off_local = free_udp_port(), free_udp_port()
    with PlantProcess(["--gcs-local-port", str(gcs_local), "--offboard-local-port", str(off_local)]) as plant:
        client = PlantClient(plant.offboard_port)
        try:
            hb = client.recv("HEARTBEAT", 10.0)
            assert hb is not None, plant.stderr()
            assert f"offboard link: local UDP port {off_local}," in plant.stderr()
            assert f"gcs link: local UDP port {gcs_local}," in plant.stderr()
        finally:
            client.close()
        # A second plant on the same local port: one line, exit 2.
        busy = subprocess.run([sys.executable, "-m", "mavguide", "plant-sim", "--gcs-local-port", str(gcs_local)],
                              capture_output=True, text=True, env=child_env(), cwd=REPO_ROOT, timeout=30)
    assert busy.returncode == 2 and busy.stderr.count("\n") == 1 and "cannot bind" in busy.stderr, busy.stderr
    bad = subprocess.run([sys.executable, "-m", "mavguide", "plant-sim", "--bind", "no.such.host.invalid"],
                         capture_output=True, text=True, env=child_env(), cwd=REPO_ROOT, timeout=30)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr


def test_default_sockets_are_loopback():
    from plant_sim.app import PlantApp

    cfg, _ = parse_config([])
    app = PlantApp(cfg)
    try:
        assert {link.sock.getsockname()[0] for link in app.links.values()} == {"127.0.0.1"}
    finally:
        for link in app.links.values():
            link.close()


def test_lockstep_trigger_setpoint_steps_on_every_setpoint(launch):
    plant, off, gcs = launch("--lockstep", "--lockstep-trigger", "setpoint")
    first = off.recv("LOCAL_POSITION_NED", 2.0)
    for _ in range(10):
        off.setpoint(123456, (0.0, 0.0, 0.0))  # never the frame's time_boot_ms
        off.recv("LOCAL_POSITION_NED", 2.0, lambda m: True)
    last = off.recv("LOCAL_POSITION_NED", 2.0)
    assert last.time_boot_ms >= first.time_boot_ms + 10 * 20
    # The default trigger (echo) does not step on such setpoints.
    plant2, off2, _ = launch("--lockstep")
    a = off2.recv("LOCAL_POSITION_NED", 2.0)
    for _ in range(5):
        off2.setpoint(123456, (0.0, 0.0, 0.0))
    time.sleep(0.3)
    b = off2.recv("LOCAL_POSITION_NED", 2.0)
    assert b.time_boot_ms == a.time_boot_ms
