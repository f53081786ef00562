"""The node against the link a real network gives and against hostile senders.

Each test is a regression test of a defect seen on the old node (issue 14): a
plant process and a node process, with a scripted relay (tests/relay.py) or extra
senders on loopback in between. Lockstep unless the fault is about time.
"""
from __future__ import annotations

import collections
import json
import os
import socket
import subprocess
import time

import numpy as np
import pytest
from conftest import MAVGUIDE, child_env, free_port
from relay import DOWN, Relay
from support.plant import PlantProcess

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.vocabulary import MAV_MODE_FLAG_SAFETY_ARMED

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

R0 = ["350", "-250", "8600"]
V0 = ["25", "-40", "-380"]


def node_cmd(port: int, *extra: str) -> list[str]:
    return [*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--json", "--no-telemetry", *extra]


def fly(fault=None, plant_args=(), node_args=(), during=None, lockstep=True):
    """One landing through a relay; returns (node exit code, summary, plant touchdown event, plant stderr)."""
    node_port = free_port()
    with Relay(node_port, fault) as relay:
        mode = ["--lockstep"] if lockstep else []
        with PlantProcess([*mode, "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, *plant_args],
                          offboard_port=relay.vehicle_port) as plant:
            node = subprocess.Popen(node_cmd(node_port, *node_args), stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, env=child_env())
            try:
                if during is not None:
                    during(relay, plant, node)
                out, err = node.communicate(timeout=150)
            finally:
                if node.poll() is None:
                    node.kill()
                    node.communicate()
            try:
                plant.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass  # a vehicle the node gave up on falls on; its touchdown is not this test's
            lines = plant.stdout().strip().splitlines()
            touchdown = json.loads(lines[-1]) if lines else None
            summary = json.loads(out.strip().splitlines()[-1])
            return node.returncode, summary, touchdown, plant.stderr(), err


def test_a_lost_armed_heartbeat_does_not_abort_the_flight(plant_variant):
    dropped = []

    def fault(direction, data, msgs):
        if direction == DOWN and not dropped and any(
                m.get_type() == "HEARTBEAT" and m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED for m in msgs):
            dropped.append(data)
            return []
        return [data]

    code, summary, touchdown, _, err = fly(fault, plant_args=plant_variant)
    assert dropped, "the fault never fired"
    assert code == 0, err[-2000:]
    assert summary["outcome"] == "landed" and touchdown["eps_r"] < 1e-3


def test_lost_command_acks_are_retried(plant_variant):
    dropped = []

    def fault(direction, data, msgs):
        for m in msgs:
            if direction == DOWN and m.get_type() == "COMMAND_ACK" and m.command not in dropped \
                    and m.command in (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM):
                dropped.append(m.command)
                return []
        return [data]

    code, summary, _, _, err = fly(fault, plant_args=plant_variant)
    assert len(dropped) == 2, dropped  # the first ACK of the mode switch and of the arming
    assert code == 0, err[-2000:]
    assert summary["landed"]


def test_every_datagram_duplicated_both_ways(plant_variant):
    code, summary, touchdown, _, err = fly(lambda direction, data, msgs: [data, data], plant_args=plant_variant)
    assert code == 0, err[-2000:]
    assert summary["landed"] and touchdown["eps_r"] < 1e-3 and touchdown["eps_v"] < 5e-3


def test_garbage_datagrams_do_not_corrupt_the_next_frames(plant_variant):
    rng = np.random.default_rng(5)

    def fault(direction, data, msgs):
        if direction == DOWN and rng.random() < 0.3:
            # Random bytes that end like the start of a MAVLink 2 frame, then the real datagram.
            junk = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes() + bytes([0xFD, 9])
            return [junk, data]
        return [data]

    code, summary, _, _, err = fly(fault, plant_args=plant_variant)
    assert code == 0, err[-2000:]
    assert summary["landed"] and summary["link"]["malformed"] > 10


def test_junk_senders_are_never_answered_and_foreign_systems_ignored(plant_variant):
    node_port = free_port()
    junk = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(60)]
    foreign = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                  mavlink.MAV_STATE_STANDBY, 3).pack(foreign)

    def during(relay, plant, node):
        deadline = time.monotonic() + 6  # before the vehicle is pinned and after
        while time.monotonic() < deadline:
            for k, s in enumerate(junk):
                # Half send random bytes, half a foreign system's heartbeat: neither may be answered.
                s.sendto(heartbeat if k % 2 else os.urandom(24), ("127.0.0.1", node_port))
            time.sleep(0.05)

    try:
        with Relay(node_port) as relay:
            with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, *plant_variant],
                              offboard_port=relay.vehicle_port):
                node = subprocess.Popen(node_cmd(node_port, "--sysid", "1"), stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True, env=child_env())
                try:
                    during(relay, None, node)
                    out, err = node.communicate(timeout=150)
                finally:
                    if node.poll() is None:
                        node.kill()
        assert node.returncode == 0, err[-2000:]
        answered = 0
        for s in junk:
            s.setblocking(False)
            try:
                while s.recvfrom(65535):
                    answered += 1
            except BlockingIOError:
                pass
        assert answered == 0
        summary = json.loads(out.strip().splitlines()[-1])
        assert summary["link"]["foreign"] > 0
    finally:
        for s in junk:
            s.close()


def test_a_foreign_vehicle_that_never_streams_a_state_is_not_pinned(plant_variant):
    """Without --sysid the first vehicle to complete the handshake (heartbeat and state) is flown."""
    node_port = free_port()
    foreign = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                  mavlink.MAV_STATE_STANDBY, 3).pack(foreign)
    try:
        node = subprocess.Popen(node_cmd(node_port), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=child_env())
        time.sleep(2.0)  # the node listens before any vehicle
        for _ in range(5):
            sender.sendto(heartbeat, ("127.0.0.1", node_port))
            time.sleep(0.05)
        with Relay(node_port) as relay:
            with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, *plant_variant],
                              offboard_port=relay.vehicle_port):
                out, err = node.communicate(timeout=150)
        assert node.returncode == 0, err[-2000:]
        assert "vehicle 1/1" in err
    finally:
        sender.close()
        if node.poll() is None:
            node.kill()


def test_a_forged_absurd_position_is_rejected(plant_variant):
    forged = []
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def fault(direction, data, msgs):
        for m in msgs:
            if direction == DOWN and m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > 10_000 and not forged:
                bad = mavlink.MAVLink_local_position_ned_message(m.time_boot_ms, 3e38, m.y, m.z, m.vx, m.vy, m.vz)
                forged.append(m.time_boot_ms)
                return [bad.pack(encoder), data]
        return [data]

    code, summary, touchdown, _, err = fly(fault, plant_args=plant_variant)
    assert forged and code == 0, err[-2000:]
    assert summary["rejected_measurements"] >= 1 and touchdown["eps_r"] < 1e-3


def test_a_hard_touchdown_is_a_crash_even_when_the_report_is_forged():
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def forged(m) -> bytes:
        name = m.get_type() == "NAMED_VALUE_FLOAT" and m.name.rstrip("\x00")
        if name and name.startswith("td_") and name != "td_t":
            return mavlink.MAVLink_named_value_float_message(m.time_boot_ms, m.name.encode(), 0.0).pack(encoder)
        return bytes(m.get_msgbuf())

    def fault(direction, data, msgs):
        # The frame's other packets (its state among them) pass as they are: only the report is forged.
        return [b"".join(map(forged, msgs))] if direction == DOWN else [data]

    # 12 m/s^2 of thrust cannot stop 380 m/s in 8.6 km: the vehicle hits the ground hard.
    code, summary, touchdown, _, err = fly(fault, plant_args=["--thrust-limit", "12"])
    assert touchdown["vertical_speed"] > 50
    assert code == 7, err[-2000:]
    assert summary["outcome"] == "crashed" and not summary["landed"]
    assert summary["touchdown_vertical_speed"] > 50 and "disagrees" in summary["eps_source"]


def test_a_blind_node_stops_sending_so_the_vehicle_failsafe_fires(plant_variant):
    marks = {}

    def during(relay, plant, node):
        deadline = time.monotonic() + 60
        while "Scenario started" not in plant.stderr() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(2.0)
        relay.blackout[DOWN] = True  # the node hears nothing; its setpoints would still go up
        marks["blackout"] = time.monotonic()
        while "Failsafe" not in plant.stderr() and time.monotonic() < marks["blackout"] + 10:
            time.sleep(0.02)
        marks["failsafe"] = time.monotonic()
        relay.blackout[DOWN] = False

    code, summary, _, stderr, err = fly(during=during, lockstep=False, plant_args=["--speedup", "1", *plant_variant])
    assert "Failsafe" in stderr
    # Node blind timeout 0.25 s + the vehicle's loss timeout 1 s, not the node's 5 s silence timeout.
    assert marks["failsafe"] - marks["blackout"] < 2.5
    assert code == 5 and summary["landed"] is False, err[-2000:]


def test_real_time_through_a_delaying_lossy_reordering_link_lands_within_10_cm(plant_variant):
    """The defect: 20 ms of one-way delay at --speedup 5 (100 ms of sim time) became a fly-away.
    Through the shipped proxy: 100 ms of sim time each way, 5 % loss, 10 % reordered, plus garbage."""
    from mavguide.link_proxy import FaultyLink, Impairments

    speedup = 5.0
    link = Impairments(delay_ms=100.0 / speedup, loss=0.05, reorder=0.1, reorder_ms=40.0 / speedup,
                       garbage_rate=20.0)
    node_port = free_port()
    with FaultyLink(("127.0.0.1", node_port), up=link, down=link, seed=7) as proxy:
        with PlantProcess(["--speedup", str(speedup), "--exit-on-touchdown", "--r0", *R0, "--v0", *V0,
                           "--wind", "any", "--seed", "5", *plant_variant],
                          offboard_port=proxy.vehicle_side_address[1]) as plant:
            node = subprocess.run(node_cmd(node_port), capture_output=True, text=True, timeout=150,
                                  env=child_env())
            plant.proc.wait(timeout=20)
            touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
    assert node.returncode == 0, node.stderr[-2000:]
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "landed" and summary["link_lag_s"] > 0.1  # it measured the delay
    assert touchdown["eps_r"] < 0.1 and touchdown["eps_v"] < 0.1


def test_lost_touchdown_reports_are_repeated_until_one_arrives():
    dropped = {}

    def lost(m) -> bool:
        if m.get_type() == "NAMED_VALUE_FLOAT" and m.name.startswith("td_") and dropped.get(m.name, 0) < 3:
            dropped[m.name] = dropped.get(m.name, 0) + 1  # the first three of each figure are lost
            return True
        return False

    def fault(direction, data, msgs):
        if direction != DOWN:
            return [data]
        kept = [bytes(m.get_msgbuf()) for m in msgs if not lost(m)]  # the frame's other packets pass
        return [b"".join(kept)] if kept else []

    code, summary, touchdown, _, err = fly(fault)
    assert dropped and code == 0, err[-2000:]
    assert summary["eps_source"] == "vehicle"
    assert summary["eps_r"] == pytest.approx(touchdown["eps_r"], rel=1e-5, abs=1e-9)


def test_a_deeply_nested_oracle_wind_file_is_a_usage_error(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)  # once a RecursionError
    out = subprocess.run(node_cmd(free_port(), "--oracle-wind", str(deep)), capture_output=True, text=True,
                         timeout=60, env=child_env())
    assert out.returncode == 2 and "nests deeper" in out.stderr and "Traceback" not in out.stderr


def test_a_stray_system_with_a_stopped_clock_is_passed_over_for_the_vehicle():
    """A system that sends a HEARTBEAT and a LOCAL_POSITION_NED before the vehicle, but whose clock
    stands at time_boot_ms 0 whatever it is answered, is not the vehicle that completes the
    handshake: the node passes over it and flies the vehicle."""
    import threading

    node_port = free_port()
    stray = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()

    def send_stray():
        while not stop.is_set():
            for msg in (mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                          mavlink.MAV_STATE_STANDBY, 3),
                        mavlink.MAVLink_local_position_ned_message(0, 10.0, 20.0, -300.0, 0.0, 0.0, 5.0)):
                sender.sendto(msg.pack(stray), ("127.0.0.1", node_port))
            stop.wait(0.1)

    thread = threading.Thread(target=send_stray, daemon=True)
    node = subprocess.Popen(node_cmd(node_port), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=child_env())
    try:
        thread.start()
        time.sleep(1.5)  # the stray is heard (and pinned first) before the vehicle starts
        with Relay(node_port) as relay:
            with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0],
                              offboard_port=relay.vehicle_port):
                out, err = node.communicate(timeout=150)
        assert node.returncode == 0, err[-2000:]
        assert "vehicle 2/1" in err and "vehicle 1/1" in err
        assert json.loads(out.strip().splitlines()[-1])["outcome"] == "landed"
    finally:
        stop.set()
        thread.join(2.0)
        sender.close()
        if node.poll() is None:
            node.kill()
            node.communicate()


def test_the_held_state_is_answered_when_the_stream_starts_not_on_the_vehicles_re_send():
    """The state the first plan is made from was heard before there was a plan to answer it with: the
    node answers it as its stream starts. It waited for the lockstep vehicle's re-send of that frame
    instead (0.2 s of wall time a landing, a fifth of a warm campaign landing); here a vehicle that
    does not re-send before the first setpoint would stall it."""
    seen, heard, answered, dropped = set(), set(), [], []

    def fault(direction, data, msgs):
        kinds = {m.get_type() for m in msgs}
        if direction != DOWN:
            heard.add("bound")  # the node speaks: what is relayed from now on reaches it
            answered.extend(kinds & {"SET_POSITION_TARGET_LOCAL_NED"})
            return [data]
        stamps = {m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"}
        if {"bound", "HEARTBEAT", "LOCAL_POSITION_NED"} <= heard and not answered and stamps & seen:
            dropped.append(data)  # the node has what it pins the vehicle on: no re-send for it now
            return []
        seen.update(stamps)
        if "bound" in heard:
            heard.update(kinds)
        return [data]

    code, summary, touchdown, _, err = fly(fault)
    assert code == 0, err[-2000:]
    assert summary["outcome"] == "landed" and touchdown["eps_r"] < 1e-3


def test_a_vehicle_that_answers_at_once_is_told_from_one_on_its_own_clock():
    """A lockstep vehicle sends everything that goes with a change in the change's datagram, so the node
    ends at once after the disarm; a vehicle on its own clock gets 0.2 s more for stragglers."""
    from mavguide.node.link import AT_ONCE, AT_ONCE_IN_ROW, AnswerDelay

    delay = AnswerDelay()
    assert not delay.at_once  # nothing sent yet
    for _ in range(AT_ONCE_IN_ROW):
        assert not delay.at_once  # a frame of a real-time vehicle may follow a send by chance
        delay.sent()
        delay.heard()
    assert delay.at_once  # every answer at once: lockstep
    delay.heard()
    assert delay.at_once  # more datagrams without a send between them change nothing
    delay.sent()
    time.sleep(2 * AT_ONCE)
    delay.heard()
    assert not delay.at_once  # its next frame came on its own clock


def test_the_node_turns_off_the_streams_nobody_reads_on_a_plant_sim_link():
    """ODOMETRY is a fifth of each frame's messages: the plant packs it, the node parses it. Without
    telemetry, the attitude, position and GPS streams only it would publish go off too."""
    asked, after, states = {}, collections.Counter(), []
    names = ("ODOMETRY", "ATTITUDE_QUATERNION", "ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT")
    off = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in names}

    def fault(direction, data, msgs):
        for m in msgs:
            interval = m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
            if direction != DOWN and interval:
                asked[int(m.param1)] = m.param2
            elif direction == DOWN and len(asked) == len(off):
                after[m.get_type()] += 1
                states.extend([m] if m.get_type() == "LOCAL_POSITION_NED" else [])
        return [data]

    code, summary, touchdown, _, err = fly(fault)
    assert code == 0, err[-2000:]
    assert summary["outcome"] == "landed" and asked == {msg_id: -1.0 for msg_id in off}
    assert len(states) > 2000 and after["ODOMETRY"] < 10  # the re-sends of a waiting frame repeat it
    assert all(after[name] == 0 for name in off.values() if name != "ODOMETRY"), after
    assert after["EXTENDED_SYS_STATE"] > 100 and after["HEARTBEAT"] > 0  # what the node reads goes on
