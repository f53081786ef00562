"""plant_sim over real UDP sockets with a pymavlink client: fields, streams, protocol
answers, offboard rules, setpoint rejection, failsafe, garbage."""
from __future__ import annotations

import math
import random
import socket
import struct
import time
from itertools import pairwise

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from support.plant import PlantClient, PlantProcess

from mavguide.mavlink import udp

pytestmark = pytest.mark.timeout(30)

HOLD_MODE = (4 << 16) | (3 << 24)
OFFBOARD_MODE = 6 << 16  # 393216


@pytest.fixture
def launch():
    """Start a plant (real subprocess) with two clients bound to its target ports."""
    running = []

    def _launch(*args):
        plant = PlantProcess(list(args))
        off, gcs = PlantClient(plant.offboard_port), PlantClient(plant.gcs_port)
        running.append((plant, off, gcs))
        plant.start()
        assert off.recv("HEARTBEAT", 10.0) is not None, plant.stderr()
        assert gcs.recv("HEARTBEAT", 5.0) is not None
        return plant, off, gcs

    yield _launch
    for plant, off, gcs in running:
        plant.stop()
        off.close()
        gcs.close()
        plant._dir.cleanup()


def stream_setpoints(client, duration, a_ned=(0.0, 0.0, 0.0), rate=25.0):
    """Real-time setpoints (time_boot_ms is ignored outside lockstep)."""
    end = time.monotonic() + duration
    while time.monotonic() < end:
        client.setpoint(0, a_ned)
        client.collect(1.0 / rate)


def test_heartbeat_fields_on_both_links_generic(launch):
    plant, off, gcs = launch("--autopilot", "generic")
    sys_status = gcs.recv("SYS_STATUS", 3.0)
    geofence = mavlink2.MAV_SYS_STATUS_GEOFENCE
    assert sys_status.onboard_control_sensors_health & geofence
    assert sys_status.onboard_control_sensors_present & geofence
    for client in (off, gcs):
        hb = client.recv("HEARTBEAT", 3.0)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.type == mavlink2.MAV_TYPE_ROCKET
        assert hb.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
        assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == HOLD_MODE
        assert hb.system_status == mavlink2.MAV_STATE_STANDBY
        assert hb.get_header().mlen > 0 and hb._msgbuf[0] == 0xFD  # MAVLink 2 framing


def test_streams_rates_and_contents(launch):
    plant, off, gcs = launch("--r0", "100", "-50", "9000", "--v0", "-10", "5", "-400")
    off.collect(0.05)  # start with an empty socket buffer
    t0 = time.monotonic()
    msgs = off.collect(1.5)
    elapsed = time.monotonic() - t0
    gmsgs = gcs.collect(0.1)  # the backlog of the same 1.5 s

    def count(ms, t):
        return sum(m.get_type() == t for m in ms)

    # State every 20 ms sim time (= wall time here), the others at 10 Hz, status at 1 Hz.
    assert abs(count(msgs, "LOCAL_POSITION_NED") - 50 * elapsed) <= 8
    for t in ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE"):
        assert abs(count(msgs, t) - 10 * elapsed) <= 3, t
        if t != "EXTENDED_SYS_STATE":  # (it has no time field)
            ms = stamps(msgs, t)
            assert set(b - a for a, b in pairwise(ms)) == {100}, t
    for t in ("SYS_STATUS", "HOME_POSITION", "HEARTBEAT"):
        assert 1 <= count(msgs, t) <= 3, t
    gcs_ms = [m.time_boot_ms for m in gmsgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(gcs_ms) > 5 and set(b - a for a, b in pairwise(gcs_ms)) == {100}  # 10 Hz there
    lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert all(m.time_boot_ms % 20 == 0 for m in lpn)
    assert all(b.time_boot_ms - a.time_boot_ms == 20 for a, b in pairwise(lpn))
    # Frozen initial state, NED: (n, e, d) = (y, x, -z).
    assert (lpn[-1].x, lpn[-1].y, lpn[-1].z) == (-50.0, 100.0, -9000.0)
    assert (lpn[-1].vx, lpn[-1].vy, lpn[-1].vz) == (5.0, -10.0, 400.0)
    scen = {m.time_boot_ms: m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "scen_t"}
    assert set(m.time_boot_ms for m in lpn[1:]) <= set(scen) and set(scen.values()) == {-1.0}
    att = next(m for m in msgs if m.get_type() == "ATTITUDE")
    assert att.pitch == pytest.approx(math.pi / 2) and att.roll == 0.0
    q = next(m for m in msgs if m.get_type() == "ATTITUDE_QUATERNION")
    assert (q.q1, q.q3) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))
    gpi = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
    home = next(m for m in msgs if m.get_type() == "HOME_POSITION")
    assert gpi.relative_alt == 9_000_000 and gpi.alt == home.altitude + 9_000_000
    assert gpi.lat < home.latitude and gpi.lon > home.longitude  # 50 m south, 100 m east
    assert gpi.vz == 32767  # 400 m/s down is beyond int16 cm/s: clamped
    sys_status = next(m for m in msgs if m.get_type() == "SYS_STATUS")
    assert not sys_status.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_GEOFENCE  # px4: no fence
    assert sys_status.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    ess = next(m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE")
    assert ess.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR


def acks_for(client, command, duration=0.4):
    return [m for m in client.collect(duration, "COMMAND_ACK") if m.command == command]


def test_commands_each_get_exactly_one_ack(launch):
    plant, off, gcs = launch()
    ack = gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    ver = gcs.recv("AUTOPILOT_VERSION", 2.0)
    for cap in ("MAVLINK2", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED"):
        assert ver.capabilities & getattr(mavlink2, f"MAV_PROTOCOL_CAPABILITY_{cap}")
    assert acks_for(gcs, mavlink2.MAV_CMD_REQUEST_MESSAGE) == []  # no second ACK

    ack = gcs.command(31999, 1, 2, 3)  # not a command the vehicle knows
    assert ack.result == mavlink2.MAV_RESULT_UNSUPPORTED
    assert acks_for(gcs, 31999) == []

    gcs.mav.command_int_send(1, 1, 0, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 0,
                             mavlink2.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
    assert gcs.recv("COMMAND_ACK", 2.0).result == mavlink2.MAV_RESULT_ACCEPTED
    assert gcs.recv("HOME_POSITION", 2.0) is not None

    assert gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, 4242).result == mavlink2.MAV_RESULT_DENIED
    # Addressed to another system: not ours, no answer.
    assert gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, 148, target=(7, 1), timeout=0.5) is None


def stamps(msgs, mtype):
    return [m.time_boot_ms for m in msgs if m.get_type() == mtype]


def test_set_and_get_message_interval(launch):
    plant, off, gcs = launch()
    att = mavlink2.MAVLINK_MSG_ID_ATTITUDE
    assert gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, att, 200_000).result == 0
    ms = stamps(gcs.collect(1.2), "ATTITUDE")[1:]  # the first may be from the old schedule
    assert len(ms) >= 3 and set(b - a for a, b in pairwise(ms)) == {200}  # 5 Hz, sim time
    ack = gcs.command(mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, att)
    assert ack.result == 0 and gcs.recv("MESSAGE_INTERVAL", 2.0).interval_us == 200_000
    assert gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1).result == 0
    gcs.collect(0.1)
    assert stamps(gcs.collect(0.5), "ATTITUDE") == []
    # The offboard link's streams are separate: still 10 Hz there. (Drop the
    # backlog first: an unread client socket overflows after ~2 s of streams.)
    off.collect(0.05)
    ms = stamps(off.collect(0.5), "ATTITUDE")
    assert len(ms) >= 3 and set(b - a for a, b in pairwise(ms)) == {100}, str(ms)
    assert gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100).result == mavlink2.MAV_RESULT_DENIED


def test_parameters(launch):
    plant, off, gcs = launch("--loss-timeout", "0.7")
    gcs.mav.param_request_list_send(1, 1)
    values = [gcs.recv("PARAM_VALUE", 2.0)]
    count = values[0].param_count
    values += [gcs.recv("PARAM_VALUE", 2.0) for _ in range(count - 1)]
    assert count >= 10 and sorted(m.param_index for m in values) == list(range(count))
    table = {m.param_id: m.param_value for m in values}
    assert table["COM_OF_LOSS_T"] == pytest.approx(0.7) and table["SCN_R0_Z"] == 9000.0

    gcs.mav.param_request_read_send(1, 1, b"VEH_MASS", -1)
    assert gcs.recv("PARAM_VALUE", 2.0).param_value == pytest.approx(1.39e5)

    gcs.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 2.5, 9)
    assert gcs.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OF_LOSS_T").param_value == 2.5
    gcs.mav.param_set_send(1, 1, b"VEH_MASS", 1.0, 9)  # read-only: unchanged value + reason
    answer = gcs.collect(0.5, ["PARAM_VALUE", "STATUSTEXT"])
    assert [m.param_value for m in answer if m.get_type() == "PARAM_VALUE"] == [pytest.approx(1.39e5)]
    assert any("read-only" in m.text for m in answer if m.get_type() == "STATUSTEXT")
    gcs.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", float("nan"), 9)
    assert gcs.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OF_LOSS_T").param_value == 2.5
    # A target the touchdown errors cannot be computed and sent from (once crashed the plant at touchdown).
    gcs.mav.param_set_send(1, 1, b"TD_RF_X", 3e38, 9)
    answer = gcs.collect(0.5, ["PARAM_VALUE", "STATUSTEXT"])
    assert [m.param_value for m in answer if m.get_type() == "PARAM_VALUE"] == [0.0]
    assert any("out of" in m.text for m in answer if m.get_type() == "STATUSTEXT")


def test_mission_ftp_timesync(launch):
    plant, off, gcs = launch()
    gcs.mav.mission_request_list_send(1, 1, mavlink2.MAV_MISSION_TYPE_FENCE)
    mc = gcs.recv("MISSION_COUNT", 2.0)
    assert mc.count == 0 and mc.mission_type == mavlink2.MAV_MISSION_TYPE_FENCE
    assert (mc.target_system, mc.target_component) == (255, 190)

    name = b"@PARAM/param.pck"
    header = struct.pack("<HBBBBBBI", 41, 0, 4, len(name), 0, 0, 0, 0)  # OpenFileRO
    gcs.mav.file_transfer_protocol_send(0, 1, 1, list((header + name).ljust(251, b"\0")))
    ftp = gcs.recv("FILE_TRANSFER_PROTOCOL", 2.0)
    seq, _, opcode, size, req_opcode = struct.unpack("<HBBBB", bytes(ftp.payload[:6]))
    assert (seq, opcode, size, req_opcode, ftp.payload[12]) == (42, 129, 1, 4, 10)  # NAK FileNotFound

    gcs.mav.timesync_send(0, 123456789)
    ts = gcs.recv("TIMESYNC", 2.0)
    assert ts.ts1 == 123456789 and ts.tc1 > 0


def test_offboard_entry_rules(launch):
    plant, off, gcs = launch()
    ack = off.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)
    assert ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert off.recv("HEARTBEAT", 2.0).custom_mode == HOLD_MODE
    assert off.command(mavlink2.MAV_CMD_DO_SET_MODE, 0, 6).result == mavlink2.MAV_RESULT_DENIED  # no custom flag
    assert off.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 2).result == mavlink2.MAV_RESULT_DENIED  # unknown mode

    stream_setpoints(off, 0.6, (0, 0, 0))
    off.setpoint(0, (0, 0, 0))
    assert off.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6).result == mavlink2.MAV_RESULT_ACCEPTED
    assert off.recv("HEARTBEAT", 2.0, lambda m: m.custom_mode == OFFBOARD_MODE) is not None
    # SET_MODE (the message QGC sends) back to hold, no ACK.
    off.mav.set_mode_send(1, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, HOLD_MODE)
    assert off.recv("HEARTBEAT", 2.0, lambda m: m.custom_mode == HOLD_MODE) is not None


def test_failsafe_on_setpoint_loss(launch):
    plant, off, gcs = launch("--loss-timeout", "0.5")
    hover = (0.0, 0.0, 0.0)  # a_sp = 0 is "thrust cancelling g0"
    stream_setpoints(off, 0.5, hover)
    off.setpoint(0, hover)
    assert off.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6).result == 0
    off.setpoint(0, hover)
    assert off.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    hb = off.recv("HEARTBEAT", 2.0, lambda m: m.system_status == mavlink2.MAV_STATE_ACTIVE)
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == OFFBOARD_MODE
    stream_setpoints(off, 0.5, hover)
    assert off.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink2.MAV_RESULT_DENIED  # in flight
    t_stop = time.monotonic()  # setpoints stop here
    text = off.recv("STATUSTEXT", 3.0, lambda m: m.severity == mavlink2.MAV_SEVERITY_CRITICAL)
    assert text is not None and "Failsafe" in text.text
    assert 0.4 < time.monotonic() - t_stop < 1.2
    hb = off.recv("HEARTBEAT", 2.0)
    assert hb.system_status == mavlink2.MAV_STATE_CRITICAL and hb.custom_mode == HOLD_MODE
    # The failsafe holds the velocity: consecutive states have the same velocity.
    lpn = [m for m in off.collect(0.3, "LOCAL_POSITION_NED")]
    assert len(lpn) > 5 and max(abs(m.vz - lpn[0].vz) for m in lpn) < 1e-3
    # Re-entering offboard needs the stream again, then clears the failsafe.
    stream_setpoints(off, 0.5, hover)
    off.setpoint(0, hover)
    assert off.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6).result == 0
    assert off.recv("HEARTBEAT", 2.0, lambda m: m.system_status == mavlink2.MAV_STATE_ACTIVE) is not None


def frame_ms(client, timeout=2.0):
    return client.recv("LOCAL_POSITION_NED", timeout).time_boot_ms


def test_bad_setpoints_rejected_and_never_advance_lockstep(launch):
    plant, off, gcs = launch("--lockstep")
    ms = frame_ms(off)
    bad = {
        "FORCE_SET": dict(type_mask=3135 | 512),
        "type_mask": dict(type_mask=0x0DFF),
        "frame": dict(frame=mavlink2.MAV_FRAME_BODY_NED),
        "target system": dict(target=(2, 1)),
        "target comp": dict(target=(1, 5)),
    }
    for why, kwargs in bad.items():
        off.setpoint(ms, (0, 0, 0), **kwargs)
        text = off.recv("STATUSTEXT", 2.0)
        assert text is not None and "rejected" in text.text, why
    off.setpoint(ms, (float("nan"), 0, 0))
    assert "non-finite" in off.recv("STATUSTEXT", 2.0).text
    # Still waiting at the same frame (the periodic re-send shows it).
    assert frame_ms(off, 1.0) == ms
    # The rejects do not count as a setpoint stream.
    assert off.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6).result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    status = off.recv("SYS_STATUS", 3.0)
    assert status.errors_count1 == 6  # rejected setpoints
    # A good echo advances exactly one step; a non-echoing one does not.
    off.setpoint(ms + 999, (0, 0, 0))
    assert frame_ms(off, 1.0) == ms
    off.setpoint(ms, (0, 0, 0))
    assert off.recv("LOCAL_POSITION_NED", 2.0, lambda m: m.time_boot_ms != ms).time_boot_ms == ms + 20


def test_garbage_datagrams_are_dropped_and_counted(launch):
    plant, off, gcs = launch()
    rng = random.Random(7)
    valid = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink2.MAVLink(None, 255, 190))
    bad_crc = bytearray(valid)
    bad_crc[-1] ^= 0xFF
    datagrams = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(200)]
    datagrams += [b"\xfd", b"\xfe\x09", valid[:7], bytes(bad_crc), valid + b"junk", b"\xfd" * 280, b""]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for target in (plant_ports(off), plant_ports(gcs)):
            for d in datagrams:
                sock.sendto(d, target)
    finally:
        sock.close()
    time.sleep(0.3)
    assert plant.proc.poll() is None
    ack = gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_SYS_STATUS)
    assert ack.result == 0
    status = gcs.recv("SYS_STATUS", 2.0)
    assert status.errors_comm >= 2 * 200  # nearly every random datagram is malformed
    assert "Traceback" not in plant.stderr()


def plant_ports(client):
    """The plant's address on this link (where its packets come from)."""
    msg = client.recv("HEARTBEAT", 3.0)
    assert msg is not None
    return next(iter(client.conn.clients))


def test_speedup_runs_sim_time_faster(launch):
    plant, off, gcs = launch("--speedup", "5")
    # 250 frames/s: a 212 kB socket buffer overflows while the test waits on the other link (CI
    # saw an 820 ms gap in the backlog), so the buffer is large and the backlog is dropped first
    off.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    while off.conn.recv_match(blocking=False) is not None:
        pass
    t0 = time.monotonic()
    ms = stamps(off.collect(0.6), "LOCAL_POSITION_NED")
    wall = time.monotonic() - t0
    assert set(b - a for a, b in pairwise(ms)) == {20}  # every step still reported
    assert (ms[-1] - ms[0]) / 1000.0 == pytest.approx(5 * wall, rel=0.2)


def test_a_frame_leaves_as_one_datagram_of_whole_packets():
    """What the plant says in one turn of its loop is one datagram per peer (one system call and one
    wake-up of the reader per frame), of whole packets that pymavlink parses back to back."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    with PlantProcess(offboard_port=sock.getsockname()[1]):
        datagrams, deadline = [], time.monotonic() + 10.0
        while len(datagrams) < 60 and time.monotonic() < deadline:
            try:
                datagrams.append(sock.recv(65535))
            except TimeoutError:
                continue
    sock.close()
    assert len(datagrams) >= 60
    per_datagram = []
    for data in datagrams:
        parser = mavlink2.MAVLink(None)
        msgs = parser.parse_buffer(data) or []
        assert sum(len(m.get_msgbuf()) for m in msgs) == len(data) <= udp.MAX_SEND
        per_datagram.append([m.get_type() for m in msgs])
    frames = [kinds for kinds in per_datagram if "LOCAL_POSITION_NED" in kinds]
    assert frames and all({"ODOMETRY", "NAMED_VALUE_FLOAT"} <= set(kinds) for kinds in frames)


def test_packets_are_joined_in_order_and_split_only_between_packets():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    packets = [mav.named_value_float_encode(i, b"x", float(i)).pack(mav) for i in range(200)]
    datagrams = udp.join_packets(packets)
    assert b"".join(datagrams) == b"".join(packets)
    assert len(datagrams) > 1 and all(len(d) <= udp.MAX_SEND for d in datagrams)
    parser = mavlink2.MAVLink(None)
    assert [m.time_boot_ms for d in datagrams for m in parser.parse_buffer(d)] == list(range(200))
