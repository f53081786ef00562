"""Hostile senders on loopback, without signing: one controller flies the vehicle, and no
socket of ours can be shared (real plant and node processes)."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import pytest
from conftest import mavlink2_sender

from plant_sim.harness import PlantProcess, child_env, free_udp_port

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
