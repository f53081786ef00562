"""Hostile senders on loopback, without signing: one controller flies the vehicle, and no
socket of ours can be shared (real plant and node processes)."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from conftest import mavlink2_sender
from support.plant import PlantProcess

from mavguide.launcher import child_env, free_udp_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

R0, V0 = ["30", "-20", "800"], ["2", "1", "-60"]


def intruder(port: int, stop: threading.Event, sent: list) -> None:
    """Steers into the ground at 200 Hz, echoing the newest frame it hears (the worst case in lockstep)."""
    conn = mavlink2_sender(port, 66)
    stamp = 0
    try:
        while not stop.is_set():
            msg = conn.recv_match(type="LOCAL_POSITION_NED", blocking=False)
            if msg is not None:
                stamp = msg.time_boot_ms
            conn.mav.set_position_target_local_ned_send(stamp, 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 0, 0, 40.0, 0, 0)
            sent.append(stamp)
            time.sleep(0.005)
    finally:
        conn.close()


def test_a_second_setpoint_sender_cannot_steer_the_vehicle():
    """Regression: a second sender at 200 Hz steered the vehicle into the ground while the node said
    "landed". The setpoint source at the offboard entry is now the one controller."""
    local = free_udp_port()
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0,
                       "--offboard-local-port", str(local)]) as plant:
        node = subprocess.Popen([sys.executable, "-m", "mavguide", "node", "--mavlink",
                                 f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
        deadline = time.monotonic() + 60
        while "Scenario started" not in plant.stderr() and time.monotonic() < deadline:
            time.sleep(0.05)
        stop, sent = threading.Event(), []
        thread = threading.Thread(target=intruder, args=(local, stop, sent))
        thread.start()
        try:
            out, err = node.communicate(timeout=120)
        finally:
            stop.set()
            thread.join()
        plant.proc.wait(timeout=15)
        touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
        log = plant.stderr()
    assert len(sent) > 50  # the intruder was at it
    assert node.returncode == 0, err[-2000:]
    assert touchdown["eps_r"] < 1e-2 and touchdown["eps_v"] < 2e-2
    assert "Setpoint refused: another controller flies" in log


def test_the_nodes_port_cannot_be_shared_with_so_reuseaddr():
    """Regression: a second socket bound to the node's port with SO_REUSEADDR stole its traffic."""
    port = free_udp_port()
    node = subprocess.Popen([sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{port}",
                             "--no-telemetry", "--connect-timeout", "20"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=child_env())
    thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                break  # the node holds the port
            finally:
                probe.close()
            time.sleep(0.1)
        thief.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with pytest.raises(OSError):
            thief.bind(("127.0.0.1", port))
    finally:
        thief.close()
        node.terminate()
        node.communicate(timeout=10)


def forged_disarmed(port: int, stop: threading.Event, sent: list) -> None:
    """Bursts of forged "disarmed" heartbeats of the vehicle's system (1) from another socket, every 20 ms."""
    from mavguide.mavlink.dialect import mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_PX4,
                                              mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16,
                                              mavlink.MAV_STATE_ACTIVE, 3).pack(mav)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        while not stop.is_set():
            for _ in range(20):
                sock.sendto(frame, ("127.0.0.1", port))
                sent.append(1)
            time.sleep(0.02)


def test_forged_disarmed_heartbeats_at_the_link_proxy_do_not_take_over_the_relay():
    """Regression: link-proxy learned the vehicle's address from every datagram on its vehicle side; a burst
    of forged "disarmed" heartbeats from another port redirected the relay and the vehicle crashed. It now
    learns the vehicle once, from valid MAVLink of its system, and drops the forger's datagrams."""
    node_port = free_udp_port()
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0]) as plant:
        proxy = subprocess.Popen([sys.executable, "-m", "mavguide", "link-proxy", "--vehicle-side",
                                  f"127.0.0.1:{plant.offboard_port}", "--node", f"127.0.0.1:{node_port}"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
        node = subprocess.Popen([sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{node_port}",
                                 "--json", "--no-telemetry"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=child_env())
        stop, sent = threading.Event(), []
        thread = threading.Thread(target=forged_disarmed, args=(plant.offboard_port, stop, sent))
        try:
            deadline = time.monotonic() + 90
            while "Scenario started" not in plant.stderr() and time.monotonic() < deadline and node.poll() is None:
                time.sleep(0.05)
            thread.start()
            out, err = node.communicate(timeout=120)
        finally:
            stop.set()
            if thread.is_alive():
                thread.join()
            proxy.send_signal(signal.SIGINT)
            proxy_out, proxy_err = proxy.communicate(timeout=20)
            for proc in (node, proxy):
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        assert node.returncode == 0, err[-2000:]
        plant.proc.wait(timeout=15)
        touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
    assert len(sent) > 100  # the forger was at it
    assert touchdown["eps_r"] < 1e-2 and touchdown["eps_v"] < 2e-2
    counters = json.loads(proxy_out.strip().splitlines()[-1])
    assert 0.9 * len(sent) <= counters["down"]["foreign"] <= len(sent), (counters, len(sent))  # the last in flight
    assert "datagrams on the vehicle side not from the vehicle" in proxy_err


def _bridge(udp: int, tcp: int, tmp_path) -> subprocess.Popen:
    """``mavguide bridge`` on ``udpin:127.0.0.1:udp``, its Zenoh session alone on ``tcp``."""
    from mavguide.telemetry.network.config import isolated_config_dict

    cfg = tmp_path / "bridge.json5"
    cfg.write_text(json.dumps(isolated_config_dict(tcp, listen=True, connect=False)))
    return subprocess.Popen([sys.executable, "-m", "mavguide", "bridge", "--mavlink", f"udpin:127.0.0.1:{udp}",
                             "--zenoh-config", str(cfg)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=child_env())


def test_the_bridges_port_cannot_be_shared_with_so_reuseaddr(tmp_path, tcp_port):
    """Regression: the bridge's pymavlink udpin socket set SO_REUSEADDR; a second socket with it shared
    the port and took 50 of 50 datagrams. The bridge's socket is ours: the second bind fails."""
    port = free_udp_port()
    bridge = _bridge(port, tcp_port, tmp_path)
    thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        line = bridge.stderr.readline()  # printed once the link and the session are open
        assert f"udpin:127.0.0.1:{port} -> mavguide/" in line, line + bridge.stderr.read()
        thief.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with pytest.raises(OSError):
            thief.bind(("127.0.0.1", port))
    finally:
        thief.close()
        bridge.terminate()
        bridge.communicate(timeout=10)


def test_a_bridge_whose_port_is_taken_says_so_and_exits_2(tmp_path, tcp_port):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # what let pymavlink's socket share it
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        bridge = _bridge(port, tcp_port, tmp_path)
        try:
            out, err = bridge.communicate(timeout=30)
        finally:
            if bridge.poll() is None:
                bridge.kill()
                bridge.communicate()
    assert bridge.returncode == 2
    assert err.strip().splitlines() == [f"mavguide bridge: error: cannot listen on udpin:127.0.0.1:{port}: "
                                        "Address already in use"], err


def attacker(ports: list[int], stop: threading.Event, count: list) -> None:
    """Every forged command of the issue, unsigned and signed with a wrong key, on both links,
    with setpoints echoing the newest frame (lockstep echo injection), until stopped."""
    wrong = bytes(range(100, 132))
    conns = [mavlink2_sender(port, 66, key) for port in ports for key in (None, wrong)]
    stamp = 0
    try:
        while not stop.is_set():
            for conn in conns:
                msg = conn.recv_match(type="LOCAL_POSITION_NED", blocking=False)
                if msg is not None:
                    stamp = msg.time_boot_ms
                mav = conn.mav
                mav.heartbeat_send(6, 8, 0, 0, 0)
                mav.command_long_send(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)  # force disarm
                mav.command_long_send(1, 1, 176, 0, 29, 4, 3, 0, 0, 0, 0)  # HOLD
                mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.02, 9)
                mav.command_long_send(1, 1, 511, 0, 32, -1, 0, 0, 0, 0, 0)  # stop LOCAL_POSITION_NED
                mav.set_position_target_local_ned_send(stamp, 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 0, 0, 40.0, 0, 0)
                count.append(1)
            time.sleep(0.01)
    finally:
        for conn in conns:
            conn.close()


@pytest.mark.slow
def test_a_signed_landing_is_untouched_by_every_forged_command(tmp_path):
    """Signing on: force-disarm, HOLD, a failsafe parameter, a stopped state stream and echoed
    setpoints, unsigned or signed with another key, from both links, all through the landing."""
    from mavguide.mavlink.signing import write_key

    key = tmp_path / "key"
    write_key(key)
    gcs, offboard = free_udp_port(), free_udp_port()
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, "--signing-key", str(key),
                       "--gcs-local-port", str(gcs), "--offboard-local-port", str(offboard)]) as plant:
        stop, count = threading.Event(), []
        thread = threading.Thread(target=attacker, args=([gcs, offboard], stop, count))
        thread.start()
        try:
            node = subprocess.run([sys.executable, "-m", "mavguide", "node", "--mavlink",
                                   f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry",
                                   "--signing-key", str(key)], capture_output=True, text=True, timeout=150,
                                  env=child_env())
        finally:
            stop.set()
            thread.join()
        plant.proc.wait(timeout=15)
        touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
    assert len(count) > 100
    assert node.returncode == 0, node.stderr[-2000:]
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["landed"] and not summary["failsafe"]
    assert touchdown["eps_r"] < 1e-2 and touchdown["eps_v"] < 2e-2


@pytest.mark.parametrize("named, lands", [("245:191", True), ("250:190", False)])
def test_a_named_controller_is_the_only_one(named, lands):
    from mavguide.defaults import NODE_COMPID, NODE_SYSID

    if lands:
        named = f"{NODE_SYSID}:{NODE_COMPID}"
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0,
                       "--offboard-controller", named]) as plant:
        node = subprocess.run([sys.executable, "-m", "mavguide", "node", "--mavlink",
                               f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry",
                               "--connect-timeout", "10"], capture_output=True, text=True, timeout=120,
                              env=child_env())
        log = plant.stderr()
    if lands:
        assert node.returncode == 0, node.stderr[-2000:]
    else:
        assert node.returncode != 0 and "Setpoint refused: another controller flies" in log
