"""MAVLink 2 signing: the check against pymavlink's signer, key files, and real plant and node processes."""
from __future__ import annotations

import json
import os
import re
import socket
import stat
import subprocess
import sys
import threading
import time

import pytest
from conftest import MAVGUIDE, mavlink2_sender
from support.plant import PlantProcess

from mavguide.launcher import child_env, free_port, free_udp_port
from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.signing import (
    MAX_STREAMS,
    READ_ONLY,
    SignatureCheck,
    SigningPolicy,
    StreamTable,
    follow_clock,
    load_key,
    sign_outgoing,
    timestamp_now,
    write_key,
)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def encoder(key: bytes | None, system: int = 255, link_id: int = 0):
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=190)
    if key is not None:
        sign_outgoing(mav, key, link_id)
    return mav


def decoded(frame: bytes):
    parser = mavlink.MAVLink(None)
    return parser.parse_buffer(frame)[0]


def heartbeat(mav) -> bytes:
    return bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))


def arm(mav) -> bytes:
    return bytes(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))


# ---------------------------------------------------------------------- the check
def test_frames_signed_by_pymavlink_with_our_key_pass_and_others_do_not():
    check = SignatureCheck(SigningPolicy(KEY))
    assert check.accept(decoded(arm(encoder(KEY))))
    assert not check.accept(decoded(arm(encoder(OTHER))))
    assert not check.accept(decoded(arm(encoder(None))))
    assert check.refused == {"bad signature": 1, "unsigned": 1}


def test_a_replayed_frame_is_refused():
    check = SignatureCheck(SigningPolicy(KEY))
    frame = arm(encoder(KEY))
    assert check.accept(decoded(frame))
    assert not check.accept(decoded(frame))
    assert check.refused == {"replayed": 1}


def test_a_new_stream_more_than_a_minute_old_is_refused():
    mav = encoder(KEY)
    mav.signing.timestamp = timestamp_now() - 2 * 60 * 100_000  # a recording two minutes old
    check = SignatureCheck(SigningPolicy(KEY))
    assert not check.accept(decoded(arm(mav)))
    assert check.refused == {"stale": 1}


def test_a_forged_future_timestamp_does_not_lock_the_sender_out():
    """pymavlink's own check stores a stream's timestamp before comparing the signature: one
    forged frame stamped in the future makes every real frame "old". Ours compares first."""
    forger = encoder(OTHER)
    forger.signing.timestamp = timestamp_now() + 10**9
    check = SignatureCheck(SigningPolicy(KEY))
    assert not check.accept(decoded(arm(forger)))
    assert check.accept(decoded(arm(encoder(KEY))))

    victim = mavlink.MAVLink(None)  # pymavlink's check, for the record
    victim.signing.secret_key = KEY
    with pytest.raises(mavlink.MAVError, match="signature"):
        victim.parse_buffer(arm(forger))  # refused, but its timestamp is kept
    with pytest.raises(mavlink.MAVError, match="signature"):
        victim.parse_buffer(arm(encoder(KEY)))


def test_unsigned_messages_pass_only_by_name_and_never_a_command():
    check = SignatureCheck(SigningPolicy(KEY, READ_ONLY))
    plain = encoder(None)
    assert check.accept(decoded(heartbeat(plain)))
    assert not check.accept(decoded(arm(plain)))
    assert not {"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_SET", "SET_POSITION_TARGET_LOCAL_NED",
                "SET_MESSAGE_INTERVAL", "REQUEST_DATA_STREAM"} & READ_ONLY


def test_timestamps_follow_the_clock_on_every_send():
    """pymavlink adds 10 us per frame to a timestamp set once: a sender made two minutes ago
    is "stale" to every new peer unless each frame takes the clock."""
    mav = encoder(KEY)
    mav.signing.timestamp = timestamp_now() - 2 * 60 * 100_000  # its state two minutes after it was made
    follow_clock(mav)
    assert SignatureCheck(SigningPolicy(KEY)).accept(decoded(arm(mav)))
    ahead = mav.signing.timestamp + 10**6  # never decreasing, even when the clock is behind
    mav.signing.timestamp = ahead
    follow_clock(mav)
    assert mav.signing.timestamp == ahead


def test_checks_sharing_a_table_refuse_a_frame_the_other_took():
    table = StreamTable()
    gcs, offboard = SignatureCheck(SigningPolicy(KEY), table), SignatureCheck(SigningPolicy(KEY), table)
    frame = arm(encoder(KEY))
    assert gcs.accept(decoded(frame))
    assert offboard.refusal(decoded(frame)) == "replayed"


def test_a_peer_link_id_refuses_frames_signed_for_another_link():
    check = SignatureCheck(SigningPolicy(KEY, peer_link_id=1))
    assert check.refusal(decoded(heartbeat(encoder(KEY, link_id=0)))) == "wrong link id"
    assert check.accept(decoded(heartbeat(encoder(KEY, link_id=1))))
    assert len(check.table) == 1  # the refused frame left no stream behind


def test_streams_remembered_are_bounded():
    check = SignatureCheck(SigningPolicy(KEY))
    for system in range(1, 3 * MAX_STREAMS):
        assert check.accept(decoded(heartbeat(encoder(KEY, system=system))))
    assert len(check.table) == MAX_STREAMS


# ---------------------------------------------------------------------- key files
def test_keygen_writes_a_private_key_and_refuses_to_overwrite(tmp_path):
    path = tmp_path / "key"
    out = subprocess.run([sys.executable, "-m", "mavguide", "keygen", str(path)], capture_output=True, text=True,
                         env=child_env(), timeout=30)
    assert out.returncode == 0, out.stderr
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    key = load_key(path)
    assert len(key) == 32 and key != load_key_written_again(tmp_path)
    again = subprocess.run([sys.executable, "-m", "mavguide", "keygen", str(path)], capture_output=True,
                           text=True, env=child_env(), timeout=30)
    assert again.returncode == 2 and "exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1


def load_key_written_again(tmp_path):
    write_key(tmp_path / "second")
    return load_key(tmp_path / "second")


@pytest.mark.parametrize("command", [["plant-sim"], ["node"]])
def test_a_bad_key_file_is_a_usage_error(tmp_path, command):
    (tmp_path / "bad").write_text("not a key")
    out = subprocess.run([sys.executable, "-m", "mavguide", *command, "--signing-key", str(tmp_path / "bad")],
                         capture_output=True, text=True, env=child_env(), timeout=30)
    assert out.returncode == 2
    assert "--signing-key" in out.stderr and len(out.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------------- real processes
@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "signing.key"
    write_key(path)
    return path


def signed_plant(key_file, *args):
    """A plant with both links signed, on known local ports: (process, {link: local port})."""
    ports = {"gcs": free_udp_port(), "offboard": free_udp_port()}
    plant = PlantProcess(["--signing-key", str(key_file), "--gcs-local-port", str(ports["gcs"]),
                          "--offboard-local-port", str(ports["offboard"]), *args])
    return plant, ports


def wait_ready(plant: PlantProcess, timeout: float = 30.0) -> None:
    """Until the plant has bound its sockets (a datagram sent before is lost)."""
    deadline = time.monotonic() + timeout
    while "offboard link: local UDP port" not in plant.stderr():
        assert time.monotonic() < deadline and plant.proc.poll() is None, plant.stderr()[-2000:]
        time.sleep(0.1)


def client(port: int, key: bytes | None, system: int = 250):
    """A sender to the plant's local ``port`` (its answers come back to this socket)."""
    return mavlink2_sender(port, system, key)


def replies(conn, seconds: float) -> list:
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["COMMAND_ACK", "PARAM_VALUE"], blocking=True, timeout=0.1)
        if msg is not None:
            out.append(msg)
    return out


def set_hold(conn) -> None:
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 29, 4, 3, 0, 0, 0, 0)


@pytest.mark.integration
def test_a_signed_plant_takes_only_signed_commands_and_read_only_requests(key_file):
    key = load_key(key_file)
    plant, ports = signed_plant(key_file)
    with plant:
        wait_ready(plant)
        assert "unsigned" not in plant.stderr()
        for link, unsigned_reads in (("gcs", True), ("offboard", False)):
            # each client reads at once after it sends: a peer that does not read for a second
            # or two overflows its socket buffer with the vehicle's streams, and a reply is lost
            stranger = client(ports[link], None, 250)
            try:
                stranger.mav.heartbeat_send(6, 8, 0, 0, 0)
                set_hold(stranger)
                stranger.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
                stranger.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.02, mavlink.MAV_PARAM_TYPE_REAL32)
                seen = replies(stranger, 1.0)
            finally:
                stranger.close()
            assert not [m for m in seen if m.get_type() == "COMMAND_ACK"]  # no answer to an unsigned command
            values = [round(m.param_value, 3) for m in seen if m.get_type() == "PARAM_VALUE"]
            assert values == ([1.0] if unsigned_reads else [])  # the read answered, the write ignored
            for key_used, system, accepted in ((OTHER, 251, False), (key, 252 + (link == "offboard"), True)):
                conn = client(ports[link], key_used, system)
                try:
                    conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                    set_hold(conn)
                    reply = [m for m in replies(conn, 1.0) if m.get_type() == "COMMAND_ACK"]
                finally:
                    conn.close()
                if accepted:
                    assert reply and reply[0].result == mavlink.MAV_RESULT_ACCEPTED and reply[0].get_signed()
                else:
                    assert not reply


@pytest.mark.integration
def test_a_replayed_signed_command_is_refused(key_file):
    key = load_key(key_file)
    plant, ports = signed_plant(key_file)
    with plant:
        wait_ready(plant)
        owner = client(ports["offboard"], key)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            frame = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 29, 4, 3, 0, 0, 0,
                                                         0).pack(owner.mav)
            owner.write(frame)
            assert [m for m in replies(owner, 1.0) if m.get_type() == "COMMAND_ACK"]
            sock.bind(("127.0.0.1", 0))
            sock.sendto(frame, ("127.0.0.1", ports["offboard"]))  # the same bytes, from another port
            owner.write(frame)  # and again from the owner's
            assert not [m for m in replies(owner, 1.0) if m.get_type() == "COMMAND_ACK"]
        finally:
            owner.close()
            sock.close()


@pytest.mark.integration
@pytest.mark.slow
def test_a_signed_node_lands_a_signed_plant_and_an_unsigned_plant_is_silent(key_file):
    plant_args = ["--lockstep", "--exit-on-touchdown", "--r0", "30", "-20", "800", "--v0", "2", "1", "-60"]
    node_args = ["--json", "--no-telemetry", "--signing-key", str(key_file)]
    with PlantProcess([*plant_args, "--signing-key", str(key_file)]) as plant:
        node = subprocess.run([sys.executable, "-m", "mavguide", "node", "--mavlink",
                               f"udpin:127.0.0.1:{plant.offboard_port}", *node_args], capture_output=True,
                              text=True, timeout=120, env=child_env())
        plant.proc.wait(timeout=15)
    assert node.returncode == 0, node.stderr[-2000:]
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["landed"] and summary["eps_r"] < 1e-2 and summary["link"]["refused"] == 0

    with PlantProcess(plant_args) as plant:  # unsigned: the node hears nothing it may believe
        node = subprocess.run([sys.executable, "-m", "mavguide", "node", "--mavlink",
                               f"udpin:127.0.0.1:{plant.offboard_port}", *node_args, "--connect-timeout", "3"],
                              capture_output=True, text=True, timeout=60, env=child_env())
        assert "links are unsigned" in plant.stderr()
    assert node.returncode == 4, node.stderr[-2000:]
    assert json.loads(node.stdout.strip().splitlines()[-1])["exit_code"] == 4
    assert "; signed frames refused: " in node.stderr and " unsigned (first: " in node.stderr  # and why


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_signed_bridge_publishes_only_frames_signed_with_its_key(key_file, tmp_path):
    """A forger on the tapped link cannot write into the telemetry (the Zenoh keys the loggers record)."""
    import zenoh

    from mavguide.telemetry.network.config import isolated_config_dict

    key = load_key(key_file)
    zport, udp = free_port(), free_udp_port()
    config = tmp_path / "bridge.json5"
    config.write_text(json.dumps(isolated_config_dict(zport, listen=True, connect=False)))
    bridge = subprocess.Popen([sys.executable, "-m", "mavguide", "bridge", "--mavlink", f"udpin:127.0.0.1:{udp}",
                               "--vehicle", "sv", "--signing-key", str(key_file), "--zenoh-config", str(config)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
    texts: list[str] = []
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(isolated_config_dict(zport, listen=False, connect=True))))
    try:
        session.declare_subscriber("mavguide/sv/mavlink/STATUSTEXT",
                                   lambda s: texts.append(decoded(s.payload.to_bytes()).text))
        vehicle, forger = mavlink2_sender(udp, 1, key), mavlink2_sender(udp, 1, OTHER)
        deadline = time.monotonic() + 40
        while not any(t.startswith("real") for t in texts) and time.monotonic() < deadline:
            forger.mav.statustext_send(4, b"forged")
            vehicle.mav.statustext_send(4, b"real")
            unsigned = mavlink2_sender(udp, 1)
            unsigned.mav.statustext_send(4, b"unsigned")
            unsigned.close()
            time.sleep(0.2)
        time.sleep(0.5)
        for conn in (vehicle, forger):
            conn.close()
    finally:
        session.close()
        bridge.terminate()
        bridge.communicate(timeout=20)
    assert "real" in texts
    assert "forged" not in texts and "unsigned" not in texts


@pytest.mark.integration
@pytest.mark.parametrize("recorded, replayed", [("gcs", "offboard"), ("offboard", "gcs")])
def test_a_signed_command_recorded_on_one_link_is_refused_on_the_other(key_file, recorded, replayed):
    """The links share the vehicle's replay table: a ground station's signed SET_MESSAGE_INTERVAL,
    replayed to the offboard link, would stop the state stream the node flies on."""
    key = load_key(key_file)
    plant, ports = signed_plant(key_file)
    with plant:
        wait_ready(plant)
        owner, replayer = client(ports[recorded], key, 252), client(ports[replayed], None, 250)
        try:
            frame = mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1,
                0, 0, 0, 0, 0).pack(owner.mav)
            owner.write(frame)
            assert [m for m in replies(owner, 1.0) if m.get_type() == "COMMAND_ACK"]
            replayer.write(frame)
            assert not [m for m in replies(replayer, 1.0) if m.get_type() == "COMMAND_ACK"]
        finally:
            owner.close()
            replayer.close()
        assert f"{replayed}: refused replayed COMMAND_LONG" in plant.stderr()


#: Runs a mavguide command in which the objects of one class (argv[1], module.Class) are made
#: with the wall clock two minutes back: a plant or node whose links were made two minutes
#: before they talk (one started long before its peer, or that waited for it).
MADE_EARLIER = """
import importlib, sys, time
module, name = sys.argv[1].rsplit(".", 1)
cls = getattr(importlib.import_module(module), name)
made, real = cls.__init__, time.time
def made_earlier(self, *args, **kwargs):
    time.time = lambda: real() - 120.0
    try:
        made(self, *args, **kwargs)
    finally:
        time.time = real
cls.__init__ = made_earlier
from mavguide.cli.main import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.integration
@pytest.mark.slow
def test_a_plant_and_a_node_whose_links_were_made_two_minutes_before_they_talk_still_fly(key_file):
    """Signing timestamps follow the clock on every send: a plant that has run for two minutes
    (or a node that waited that long) is not "stale" to a peer that is new to it."""
    plant_args = ["--lockstep", "--exit-on-touchdown", "--r0", "30", "-20", "800", "--v0", "2", "1", "-60",
                  "--signing-key", str(key_file)]
    plant = PlantProcess(plant_args)
    plant.args[1:3] = ["-c", MADE_EARLIER, "plant_sim.app.PlantApp"]
    with plant:
        node = subprocess.run([sys.executable, "-c", MADE_EARLIER, "mavguide.node.link.NodeLink", "node",
                               "--mavlink", f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry",
                               "--signing-key", str(key_file), "--connect-timeout", "20"],
                              capture_output=True, text=True, timeout=120, env=child_env())
        assert node.returncode == 0, node.stderr[-2000:] + plant.stderr()[-2000:]
        plant.proc.wait(timeout=15)
        assert "refused stale" not in plant.stderr()
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["landed"] and summary["link"]["refused"] == 0


@pytest.mark.integration
@pytest.mark.slow
def test_a_keyless_relay_of_the_gcs_link_is_not_pinned_and_the_vehicle_is_flown(key_file):
    """A process without the key joins the ground-station link (an unsigned heartbeat is allowed
    there) and relays the vehicle's signed frames to the node's port, its newest heartbeat
    over and over so that it is heard first: the node refuses frames the vehicle signed for
    another link, pins the vehicle's own address and lands it."""
    node_port = free_udp_port()
    ports = {"gcs": free_udp_port(), "offboard": free_udp_port()}
    plant = PlantProcess(["--signing-key", str(key_file), "--gcs-local-port", str(ports["gcs"]),
                          "--offboard-local-port", str(ports["offboard"]), "--exit-on-touchdown",
                          "--r0", "10", "-5", "200", "--v0", "1", "0", "-25"], offboard_port=node_port)
    stop = threading.Event()
    relayed = []

    def relay() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.02)
        hello = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
            mavlink.MAVLink(None, srcSystem=250, srcComponent=190)))
        newest_heartbeat, said_hello, said_beat = None, 0.0, 0.0
        try:
            while not stop.is_set():
                if time.monotonic() - said_hello > 0.5:
                    sock.sendto(hello, ("127.0.0.1", ports["gcs"]))
                    said_hello = time.monotonic()
                try:
                    data, _ = sock.recvfrom(65535)
                except TimeoutError:
                    data = b""
                if data:
                    sock.sendto(data, ("127.0.0.1", node_port))
                    relayed.append(len(data))
                    msgs = mavlink.MAVLink(None).parse_buffer(data) or []
                    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
                    newest_heartbeat = bytes(beats[-1].get_msgbuf()) if beats else newest_heartbeat
                if newest_heartbeat is not None and time.monotonic() - said_beat > 0.02:
                    sock.sendto(newest_heartbeat, ("127.0.0.1", node_port))
                    said_beat = time.monotonic()
        finally:
            sock.close()

    thread = threading.Thread(target=relay, daemon=True)
    with plant:
        wait_ready(plant)
        thread.start()
        try:
            time.sleep(1.5)  # the relay hears the vehicle's heartbeat before the node starts
            node = subprocess.run([*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{node_port}", "--json",
                                   "--no-telemetry", "--signing-key", str(key_file), "--connect-timeout", "15"],
                                  capture_output=True, text=True, timeout=120, env=child_env())
        finally:
            stop.set()
            thread.join(timeout=5)
    assert relayed
    assert node.returncode == 0, node.stderr[-2000:]
    assert f"at 127.0.0.1:{ports['offboard']} " in node.stderr
    # the node names the first refused frame of each reason: any of the relayed frames
    assert re.search(r"refused wrong link id [A-Z_]+ of 1/1 from 127\.0\.0\.1:\d+: signed for another", node.stderr)
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["landed"] and summary["link"]["refusals"].get("wrong link id", 0) > 0


@pytest.mark.integration
def test_a_node_says_why_it_refused_the_vehicles_signed_frames(key_file, tmp_path):
    other = tmp_path / "other.key"
    write_key(other)
    with PlantProcess(["--signing-key", str(other)]) as plant:
        node = subprocess.run([*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{plant.offboard_port}", "--json",
                               "--no-telemetry", "--signing-key", str(key_file), "--connect-timeout", "3"],
                              capture_output=True, text=True, timeout=60, env=child_env())
    assert node.returncode == 4, node.stderr[-2000:]
    lines = node.stderr.strip().splitlines()
    assert lines[0].startswith("[node") and "refused bad signature " in lines[0] and " of 1/1 " in lines[0]
    assert lines[-1].startswith("mavguide node: error: no vehicle heartbeat")
    assert "; signed frames refused: " in lines[-1] and " bad signature (first: " in lines[-1]
