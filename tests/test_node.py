"""The guidance node end to end: real plant_sim and node processes over UDP (lockstep)."""
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from support.plant import PlantProcess

from mavguide.launcher import child_env, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
R0 = ["350", "-250", "8600"]
V0 = ["25", "-40", "-380"]


def run_node(port: int, *extra: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--json",
           "--no-telemetry", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=child_env(), cwd=ROOT)


def land(plant_args, *node_args):
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, *plant_args]) as plant:
        node = run_node(plant.offboard_port, *node_args)
        plant.proc.wait(timeout=15)
        touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
    assert node.returncode == 0, node.stderr[-2000:]
    return json.loads(node.stdout.strip().splitlines()[-1]), touchdown


def test_a_turns_frames_leave_the_node_as_one_datagram():
    """A turn's TIMESYNC reply, heartbeat and setpoint wake the vehicle once: one datagram, the
    packets in the order sent; outside a turn each packet is a datagram of its own."""
    import socket

    from mavguide.node.config import NodeConfig
    from mavguide.node.link import open_link

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.5)
    link = open_link(NodeConfig(mavlink=f"udpin:127.0.0.1:{free_udp_port()}"))
    try:
        link.pin(1, 1, peer.getsockname())
        mav = link.mav
        with link.together():
            link.send(mav.timesync_encode(0, 5))
            link.send(mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0))
            link.send(mav.set_position_target_local_ned_encode(7, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, 1, 2, 3, 0, 0))
        parser = mavlink2.MAVLink(None)
        kinds = [m.get_type() for m in parser.parse_buffer(peer.recv(65535)) or []]
        assert kinds == ["TIMESYNC", "HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED"]
        link.send(mav.timesync_encode(0, 6))
        link.send(mav.timesync_encode(0, 7))
        assert [len(parser.parse_buffer(peer.recv(65535)) or []) for _ in range(2)] == [1, 1]
        with pytest.raises(TimeoutError):
            peer.recv(65535)  # nothing held back
    finally:
        link.close()
        peer.close()


def test_windless_landing():
    summary, touchdown = land(["--wind", "none"])
    assert summary["landed"] and not summary["failsafe"] and summary["plan_failures"] == 0
    # The plant's own touchdown report (float32 over MAVLink) is what the node quotes.
    assert summary["eps_source"] == "vehicle"
    assert summary["eps_r"] == pytest.approx(touchdown["eps_r"], rel=1e-5, abs=1e-9)
    assert touchdown["eps_r"] < 1e-3 and touchdown["eps_v"] < 5e-3
    assert 40 < touchdown["t"] < 50
    # 50 Hz setpoints over the flight plus the second of streaming before offboard.
    assert summary["setpoints_sent"] >= 50 * touchdown["t"]
    assert summary["plans"] == pytest.approx(10 * touchdown["t"], rel=0.05)


def test_gusty_landing_with_gusts_unknown_to_the_guidance():
    summary, touchdown = land(["--wind", "any", "--seed", "21"])
    assert summary["landed"] and touchdown["eps_r"] < 1e-3 and touchdown["eps_v"] < 5e-3


def test_oracle_wind_file_is_used(tmp_path):
    wind = tmp_path / "wind.json"
    with PlantProcess(["--wind", "uni", "--seed", "4", "--write-wind", str(wind), "--lockstep"]):
        deadline = time.monotonic() + 10
        while not wind.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    summary, touchdown = land(["--wind-file", str(wind)], "--oracle-wind", str(wind), "--observer-gain", "0")
    # Knowing the gusts, even without the observer the landing is precise.
    assert summary["landed"] and touchdown["eps_r"] < 1e-3 and touchdown["eps_v"] < 5e-3


def test_silent_link_times_out_with_a_clear_message():
    port = free_udp_port()
    start = time.monotonic()
    out = run_node(port, "--connect-timeout", "1.5")
    assert out.returncode == 4 and time.monotonic() - start < 20
    assert "no vehicle heartbeat" in out.stderr and "Traceback" not in out.stderr
    assert json.loads(out.stdout)["landed"] is False


def test_vehicle_going_silent_mid_flight():
    with PlantProcess(["--lockstep", "--r0", *R0, "--v0", *V0]) as plant:
        proc = subprocess.Popen([sys.executable, "-m", "mavguide", "node", "--mavlink",
                                 f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry",
                                 "--silence-timeout", "1.5"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env(), cwd=ROOT)
        try:
            deadline = time.monotonic() + 30
            while "Scenario started" not in plant.stderr() and time.monotonic() < deadline:
                time.sleep(0.05)
            plant.proc.kill()  # the vehicle vanishes in flight
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 4 and "silent" in err and "Traceback" not in err


class RefusingVehicle(threading.Thread):
    """A minimal MAVLink vehicle (pymavlink on a real socket) that denies the offboard mode."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.target = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.stop = threading.Event()

    def send(self, msg):
        self.sock.sendto(msg.pack(self.mav), self.target)

    def run(self):
        parser = mavlink2.MAVLink(None)
        k = 0
        while not self.stop.is_set():
            k += 1
            if k % 25 == 1:
                self.send(mavlink2.MAVLink_heartbeat_message(9, 0, 1, 0, 3, 3))
            self.send(mavlink2.MAVLink_local_position_ned_message(20 * k, 0, 0, -9000.0, 0, 0, 400.0))
            try:
                data, _ = self.sock.recvfrom(65535)
            except OSError:
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_LONG":
                    self.send(mavlink2.MAVLink_command_ack_message(msg.command, mavlink2.MAV_RESULT_DENIED))


def test_refused_offboard_mode_is_reported():
    port = free_udp_port()
    vehicle = RefusingVehicle(port)
    vehicle.start()
    try:
        out = run_node(port, "--connect-timeout", "5", timeout=30)
    finally:
        vehicle.stop.set()
        vehicle.join(2)
    assert out.returncode == 3
    assert "refused offboard mode" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("args, needle", [
    (["--rate", "0"], "--rate"),
    (["--rate", "x"], "not a number"),
    (["--oracle-wind", "/nonexistent/wind.json"], "cannot read"),
    (["--freeze-tgo", "-1"], "freeze"),
    (["--bogus"], "unrecognized"),
])
def test_bad_flags_exit_2_with_one_line(args, needle):
    out = subprocess.run([sys.executable, "-m", "mavguide", "node", *args], capture_output=True, text=True,
                         timeout=30, env=child_env(), cwd=ROOT)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def start_node(port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{port}",
                             "--json", "--no-telemetry", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=child_env(), cwd=ROOT)


def wait_for_flight(plant: PlantProcess, seconds: float = 30.0) -> None:
    deadline = time.monotonic() + seconds
    while "Scenario started" not in plant.stderr():
        assert time.monotonic() < deadline, "the flight did not start"
        time.sleep(0.05)


@pytest.mark.parametrize("action, needle", [
    ("disarm", "disarmed in flight"),
    ("hold", "left the offboard mode"),
])
def test_losing_control_in_flight_is_a_failsafe_not_a_landing(action, needle):
    from support.plant import PlantClient

    with PlantProcess(["--lockstep", "--r0", *R0, "--v0", *V0]) as plant:
        gcs = PlantClient(plant.gcs_port)
        node = start_node(plant.offboard_port)
        try:
            wait_for_flight(plant)
            gcs.recv("HEARTBEAT", 5.0)  # the plant now knows the GCS peer
            if action == "disarm":  # a force disarm from the ground station
                ack = gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
            else:  # the ground station switches the vehicle to hold (PX4 AUTO.LOITER)
                ack = gcs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 4, 3)
            assert ack is not None and ack.result == 0
            out, err = node.communicate(timeout=30)
        finally:
            if node.poll() is None:
                node.kill()
            gcs.close()
    assert node.returncode == 5, err[-2000:]
    assert needle in err and "not landed" in err and "Traceback" not in err
    assert json.loads(out.strip().splitlines()[-1])["landed"] is False


def test_no_plan_from_the_initial_state_is_reported():
    # Falling at 400 m/s from 300 m: no energy-optimal landing time exists near the guess.
    with PlantProcess(["--lockstep", "--r0", "0", "0", "300", "--v0", "0", "0", "-400"]) as plant:
        out = run_node(plant.offboard_port, timeout=60)
    assert out.returncode == 6
    assert "cannot plan" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("r0, v0", [(["50000", "0", "9000"], ["0", "0", "-50"]),
                                    (["0", "0", "20000"], ["0", "0", "-2000"])], ids=["far", "fast"])
def test_a_vehicle_whose_plan_would_outgrow_the_spectral_tables_gets_no_plan(r0, v0):
    # The plans from these states ask for pieces of minutes (degree above 64): refused, not a SIGABRT.
    with PlantProcess(["--lockstep", "--r0", *r0, "--v0", *v0]) as plant:
        out = run_node(plant.offboard_port, timeout=120)
    assert out.returncode == 6, out.stderr[-2000:]
    assert "cannot plan" in out.stderr and "Traceback" not in out.stderr


def test_a_camera_heartbeat_of_the_same_system_is_not_the_autopilot():
    import socket

    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0]) as plant:
        node = start_node(plant.offboard_port)
        try:
            wait_for_flight(plant)
            camera = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)  # MAV_COMP_ID_CAMERA
            heartbeat = mavlink2.MAVLink_heartbeat_message(30, 8, 0, 0, 3, 3)  # camera, disarmed
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                for _ in range(3):
                    sock.sendto(heartbeat.pack(camera), ("127.0.0.1", plant.offboard_port))
                    time.sleep(0.05)
            out, err = node.communicate(timeout=60)
        finally:
            if node.poll() is None:
                node.kill()
    assert node.returncode == 0, err[-2000:]
    assert json.loads(out.strip().splitlines()[-1])["landed"] is True


def test_scenario_time_survives_a_lost_stamp():
    from mavguide.node.view import VehicleView

    view = VehicleView()
    view.armed, view.custom_mode = True, 6 << 16
    view.scen_t = {1000: -1.0, 1020: 0.0, 1040: 0.02}
    view.clock = (1040, 0.02)
    assert view.scenario_time(1040) == pytest.approx(0.02)
    # This frame's scen_t was lost: advance the last stamp.
    assert view.scenario_time(1060) == pytest.approx(0.04)
    # A frame stamped before the scenario.
    assert view.scenario_time(1000) is None
