"""plant_sim as a stand-in for PX4 on standard MAVLink: TIMESYNC, ODOMETRY, the landed state,
the auto-disarm after touchdown, and ``--standard-only`` (docs/plant_sim.md, "Standard MAVLink").

Real plant processes on loopback, pymavlink peers; the PX4 facts the plant copies are in the docs.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import struct
import subprocess
import threading
import time

import pytest
from conftest import MAVGUIDE, child_env, free_port
from support.plant import PlantClient, PlantProcess, fly_lockstep

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.vocabulary import MAV_MODE_FLAG_SAFETY_ARMED

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

HOVER = (0.0, 0.0, 0.0)  # NED kinematic acceleration 0: the velocity holds
LOW = ["--r0", "10", "-5", "30", "--v0", "0", "0", "-6"]  # 5 s to the ground at 6 m/s
#: What a vehicle tells only plant_sim's own clients: the NAMED_VALUE channel (scen_t, sp_ms,
#: thr_clip, td_*) and the debug messages a private protocol would use.
PRIVATE = {"NAMED_VALUE_FLOAT", "NAMED_VALUE_INT", "DEBUG", "DEBUG_VECT", "DEBUG_FLOAT_ARRAY"}


class TargetedTimesync(mavlink.MAVLink_timesync_message):
    """TIMESYNC with its MAVLink 2 extension fields target_system/target_component (pymavlink's
    ``common`` here has only tc1 and ts1)."""

    def __init__(self, tc1: int, ts1: int, target_system: int, target_component: int):
        super().__init__(tc1, ts1)
        self.target = (target_system, target_component)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack("<qqBB", self.tc1, self.ts1, *self.target)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


@pytest.fixture
def launch():
    running = []

    def _launch(*args, gcs=False):
        plant = PlantProcess(list(args))
        off = PlantClient(plant.offboard_port)
        other = PlantClient(plant.gcs_port) if gcs else None
        running.append((plant, off, other))
        plant.start()
        for client in (off, other):
            if client is not None:
                client.drain()  # what it sent while it loaded its dynamics
        assert off.recv("HEARTBEAT", 30.0) is not None, plant.stderr()
        return (plant, off, other) if gcs else (plant, off)

    yield _launch
    for plant, *clients in running:
        plant.stop()
        for c in clients:
            if c is not None:
                c.close()


def stream(client: PlantClient, seconds: float, types=None) -> list:
    """Send hover setpoints at 20 Hz for ``seconds``; what arrived meanwhile (of ``types``)."""
    out: list = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        client.setpoint(0, HOVER)
        out += client.collect(0.05, types)
    return out


def reply_to(client: PlantClient, ts1: int, timeout: float = 2.0):
    return client.recv("TIMESYNC", timeout, lambda m, ts1=ts1: m.tc1 != 0 and m.ts1 == ts1)


def test_lockstep_timesync_replies_echo_ts1_and_stamp_the_waiting_frames_sim_time(launch):
    plant, off = launch("--lockstep")
    lpn = off.recv("LOCAL_POSITION_NED", 10.0)
    stamps = []
    for i in range(6):
        ts1 = 1_000_000_007 * (i + 1)
        off.mav.timesync_send(0, ts1)
        reply = reply_to(off, ts1)
        assert reply is not None and reply.get_srcSystem() == 1 and reply.get_srcComponent() == 1
        # The plant's clock is sim time: in lockstep the time of the frame it waits on (tc1 > 0 even at t = 0).
        assert reply.tc1 == max(lpn.time_boot_ms * 1_000_000, 1)
        stamps.append(reply.tc1)
        off.setpoint(lpn.time_boot_ms, HOVER)
        lpn = off.recv("LOCAL_POSITION_NED", 2.0, lambda m, ms=lpn.time_boot_ms: m.time_boot_ms > ms)
    assert stamps == sorted(stamps) and stamps[-1] == stamps[1] + 4 * 20_000_000  # 50 Hz frames
    # As PX4: a request is answered whatever its target; a reply (tc1 != 0) is not answered.
    for target in (99, 1, 0):
        off.mav.send(TargetedTimesync(0, 424242 + target, target, 0))
        assert reply_to(off, 424242 + target) is not None, target
    off.mav.timesync_send(123, 5555)
    assert off.recv("TIMESYNC", 0.5, lambda m: m.ts1 == 5555 and m.tc1 != 123) is None


def test_real_time_timesync_clock_runs_between_frames_at_the_speedup(launch):
    plant, off = launch("--speedup", "4")
    replies = []
    for i in range(8):
        before = off.collect(0.1, "LOCAL_POSITION_NED")[-1]  # the newest frame, the backlog read
        wall = time.monotonic()
        off.mav.timesync_send(0, 77 + i)
        reply = reply_to(off, 77 + i)
        after = off.collect(0.2, "LOCAL_POSITION_NED")[-1]
        assert reply is not None
        # Between the newest frame heard before the request and the frames after the reply.
        assert before.time_boot_ms * 1e6 <= reply.tc1 <= after.time_boot_ms * 1e6
        replies.append((wall, reply.tc1))
        time.sleep(0.1)
    clocks = [tc1 for _, tc1 in replies]
    assert clocks == sorted(clocks) and len(set(clocks)) == len(clocks)
    assert sum(tc1 % 20_000_000 != 0 for tc1 in clocks) >= 6  # the time now, not the last frame's
    rate = (replies[-1][1] - replies[0][1]) / 1e9 / (replies[-1][0] - replies[0][0])
    assert rate == pytest.approx(4.0, rel=0.2)


def test_a_plant_behind_its_pace_keeps_its_timesync_clock_with_its_frames(launch):
    """Stopped for 0.5 s of wall time (a loaded machine), a plant at --speedup 5 is 2.5 s of sim time
    behind its pace: its TIMESYNC clock must stay the clock of its frames' stamps, not run ahead."""
    plant, off = launch("--speedup", "5")
    off.collect(0.2)
    os.kill(plant.proc.pid, signal.SIGSTOP)
    try:
        time.sleep(0.5)
        off.mav.timesync_send(0, 4242)  # waits in the socket: answered before the plant catches up
    finally:
        os.kill(plant.proc.pid, signal.SIGCONT)
    newest, reply = None, None
    for m in off.collect(0.5, ["LOCAL_POSITION_NED", "TIMESYNC"]):
        if m.get_type() == "TIMESYNC" and m.tc1 != 0 and m.ts1 == 4242:
            reply = m
            break
        if m.get_type() == "LOCAL_POSITION_NED":
            newest = m
    assert reply is not None and newest is not None
    # Within a step of the newest frame sent before the reply (the old clock: 2.5 s of sim time on).
    assert reply.tc1 <= (newest.time_boot_ms + 20) * 1_000_000, (reply.tc1, newest.time_boot_ms)


def test_timesync_requests_at_10_hz_of_sim_time_on_the_offboard_link(launch):
    plant, off, gcs = launch("--speedup", "2", gcs=True)
    seen = off.collect(3.0, ["TIMESYNC", "LOCAL_POSITION_NED"])
    requests = [m for m in seen if m.get_type() == "TIMESYNC"]
    assert all(m.tc1 == 0 for m in requests)  # requests only: nobody asked anything
    steps = {b.ts1 - a.ts1 for a, b in zip(requests, requests[1:], strict=False)}
    assert steps == {100_000_000}  # every 0.1 s of the vehicle's clock, as PX4
    assert 2.0 * 10 * 3.0 * 0.7 <= len(requests) <= 2.0 * 10 * 3.0 * 1.1
    # Stamped with the frame they go out with (the LOCAL_POSITION_NED that follows).
    for i, m in enumerate(seen[:-1]):
        if m.get_type() == "TIMESYNC":
            nxt = next(x for x in seen[i + 1:] if x.get_type() == "LOCAL_POSITION_NED")
            assert m.ts1 == nxt.time_boot_ms * 1_000_000
    assert not [m for m in gcs.collect(0.5, "TIMESYNC") if m.tc1 == 0]


def test_odometry_is_the_local_position_neds_state_in_px4s_frames(launch):
    plant, off = launch("--speedup", "2", "--profile", "realistic", "--r0", "100", "50", "3000")
    stream(off, 0.5)
    assert off.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6).result == mavlink.MAV_RESULT_ACCEPTED
    assert off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    seen = stream(off, 1.5, ["ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"])
    odom = {m.time_usec // 1000: m for m in seen if m.get_type() == "ODOMETRY"}
    lpn = {m.time_boot_ms: m for m in seen if m.get_type() == "LOCAL_POSITION_NED"}
    quat = {m.time_boot_ms: m for m in seen if m.get_type() == "ATTITUDE_QUATERNION"}
    common = sorted(set(odom) & set(lpn))
    assert len(common) >= 30 and len(odom) >= 0.9 * len(lpn)  # every frame, like the state
    above = 0
    for ms in common:
        o, p = odom[ms], lpn[ms]
        assert (o.x, o.y, o.z, o.vx, o.vy, o.vz) == (p.x, p.y, p.z, p.vx, p.vy, p.vz)  # one reading, float32
        assert o.frame_id == mavlink.MAV_FRAME_LOCAL_NED and o.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED
        assert o.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT and o.quality == 0 and o.reset_counter == 0
        pose, vel = o.pose_covariance, o.velocity_covariance
        assert [pose[i] for i in (0, 6, 11)] == [pytest.approx(0.1**2)] * 3  # the realistic profile's sigma_r
        assert [vel[i] for i in (0, 6, 11)] == [pytest.approx(0.05**2)] * 3  # ... and sigma_v
        assert sum(math.isnan(x) for x in pose) == 18 and sum(math.isnan(x) for x in vel) == 18
        if ms in quat:
            q = quat[ms]
            assert list(o.q) == [q.q1, q.q2, q.q3, q.q4]
        above += p.z < -1000.0
    assert above == len(common)  # z is NED: up is negative
    # In flight the reading is noisy (not the truth): the steps between positions all differ.
    zs = [lpn[ms].z for ms in common[-10:]]
    assert len({round(b - a, 4) for a, b in zip(zs, zs[1:], strict=False)}) > 3


def test_odometry_is_re_sent_with_the_waiting_lockstep_frame(launch):
    plant, off = launch("--lockstep")
    seen = off.collect(1.0, ["ODOMETRY", "LOCAL_POSITION_NED"])
    kinds = [m.get_type() for m in seen]
    assert kinds.count("ODOMETRY") >= 3 and kinds.count("LOCAL_POSITION_NED") >= 3
    assert {m.time_usec for m in seen if m.get_type() == "ODOMETRY"} == {0}
    assert kinds[kinds.index("ODOMETRY") + 1] == "LOCAL_POSITION_NED"  # the state ends the frame


def _landing(client: PlantClient, standard_only: bool = False):
    return fly_lockstep(client, lambda j: HOVER, standard_only=standard_only)


def _heartbeats_and_landed(messages):
    """(armed, landed_state) changes in arrival order."""
    out, armed, landed = [], None, None
    for m in messages:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        elif m.get_type() == "EXTENDED_SYS_STATE":
            landed = m.landed_state
        else:
            continue
        if armed is not None and landed is not None and (not out or out[-1] != (armed, landed)):
            out.append((armed, landed))
    return out


def test_standard_only_sends_no_private_message_over_a_landing_and_lands_the_same(launch):
    plant, off, gcs = launch("--lockstep", "--standard-only", "--exit-on-touchdown", *LOW, gcs=True)
    kinds: set[str] = set()
    for client in (off, gcs):
        client.conn.message_hooks.append(lambda _conn, m: kinds.add(m.get_type()))
    done = threading.Event()
    listener = threading.Thread(target=lambda: [gcs.collect(0.1) for _ in iter(done.is_set, True)])
    listener.start()  # the ground station link, read all along (a socket left unread drops the latest)
    try:
        flight = _landing(off, standard_only=True)
        assert plant.proc.wait(timeout=20) == 0
        off.collect(0.5)
    finally:
        done.set()
        listener.join()
    standard = {m.msgname for m in mavlink.mavlink_map.values()}
    assert {"ODOMETRY", "TIMESYNC", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "HEARTBEAT"} <= kinds
    assert not kinds & PRIVATE and kinds <= standard, kinds
    assert not flight.touchdown and all(f.sp_ms is None for f in flight.frames)
    event = json.loads(plant.stdout().strip().splitlines()[-1])
    # The same flight with the extensions: the same touchdown to the last bit.
    with PlantProcess(["--lockstep", "--exit-on-touchdown", *LOW]) as ref:
        client = PlantClient(ref.offboard_port)
        try:
            assert client.recv("HEARTBEAT", 30.0) is not None
            reference = _landing(client)
            ref.proc.wait(timeout=20)
        finally:
            client.close()
        ref_event = json.loads(ref.stdout().strip().splitlines()[-1])
    assert reference.touchdown and event == ref_event
    flown = [f.state for f in reference.frames if f.scen_t >= 0]
    n = min(len(flown), len(flight.frames))
    assert n > 200 and [f.state for f in flight.frames[:n]] == flown[:n]  # 5 s of 50 Hz frames, the same
    assert flight.frames[0].scen_t == 0.0


def test_auto_disarm_after_touchdown_then_the_plant_exits(launch):
    plant, off = launch("--lockstep", "--exit-on-touchdown", *LOW)
    heard: list = []
    off.conn.message_hooks.append(lambda _conn, m: heard.append(m))
    _landing(off)
    landed_wall = time.monotonic()
    while plant.proc.poll() is None and time.monotonic() < landed_wall + 20:
        off.collect(0.1)
    assert plant.proc.wait(timeout=1) == 0
    assert time.monotonic() - landed_wall >= 1.5  # it waited for the disarm before exiting
    # Disarmed, armed in the air, armed on the ground after touchdown as PX4, then the auto-disarm.
    states = _heartbeats_and_landed(heard)
    in_air, on_ground = mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_ON_GROUND
    assert states == [(False, in_air), (True, in_air), (True, on_ground), (False, on_ground)], states
    waited = float(re.search(r"auto-disarm ([0-9.]+) s after touchdown", plant.stderr()).group(1))
    assert 2.0 <= waited < 2.5  # COM_DISARM_LAND's default, on wall time: the client stopped stepping


def test_disarm_land_off_keeps_the_vehicle_armed_and_exits_after_touchdown(launch):
    plant, off, gcs = launch("--lockstep", "--exit-on-touchdown", "--disarm-land", "0", *LOW, gcs=True)
    _landing(off)
    assert plant.proc.wait(timeout=10) == 0
    assert "auto-disarm" not in plant.stderr()


def test_a_lockstep_landing_by_the_node_moves_landed_state_in_air_to_on_ground_then_disarms(tmp_path):
    """The existing node flies; a ground station on the other link watches the landed state."""
    node_port = free_port()
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", "350", "-250", "8600",
                       "--v0", "25", "-40", "-380"], offboard_port=node_port) as plant:
        gcs = PlantClient(plant.gcs_port)
        out_path, err_path = tmp_path / "node.out", tmp_path / "node.err"
        with open(out_path, "w") as out_file, open(err_path, "w") as err_file:
            node = subprocess.Popen([*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{node_port}", "--json",
                                     "--no-telemetry"], stdout=out_file, stderr=err_file, env=child_env())
        try:
            heard = []
            deadline = time.monotonic() + 120
            while plant.proc.poll() is None and time.monotonic() < deadline:
                heard += gcs.collect(0.2, ["HEARTBEAT", "EXTENDED_SYS_STATE"])
            node.wait(timeout=30)
        finally:
            if node.poll() is None:
                node.kill()
                node.wait()
            gcs.close()
        out, err = out_path.read_text(), err_path.read_text()
        touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
        plant_err = plant.stderr()
    assert node.returncode == 0, err[-2000:]
    states = _heartbeats_and_landed(heard)
    in_air, on_ground = mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_ON_GROUND
    # Aloft from the first frame (the scenario starts at 8.6 km): IN_AIR, disarmed then armed;
    # touchdown: ON_GROUND still armed; the auto-disarm.
    assert states == [(False, in_air), (True, in_air), (True, on_ground), (False, on_ground)], states
    assert json.loads(out.strip().splitlines()[-1])["outcome"] == "landed"
    assert touchdown["event"] == "touchdown" and touchdown["eps_r"] < 1e-3
    # The node steps the landed vehicle on to its disarm: 2 s of sim time, well before 2 s of wall time.
    sim_s, wall_s = map(float, re.search(r"\(([0-9.]+) s of sim time, ([0-9.]+) s of wall time\)",
                                        plant_err).groups())
    assert sim_s >= 2.0 and wall_s < 1.5
