"""MAVProxy as the ground station of plant_sim: it detects the vehicle, downloads the
parameters, arms, switches PX4 modes and logs a flight that pymavlink's log tools read."""
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from support.plant import PlantClient, PlantProcess

pytestmark = pytest.mark.timeout(60)

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


@pytest.mark.skipif(not os.path.exists(MAVPROXY), reason="mavproxy.py not installed")
def test_mavproxy_detects_fetches_params_and_arms(tmp_path):
    out_path = tmp_path / "mavproxy.out"
    with PlantProcess() as plant:
        # `repeat` re-sends the arm command every second: a command given at start-up
        # would go out before MAVProxy knows the vehicle's address.
        cmd = [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{plant.gcs_port}", "--daemon",
               "--non-interactive", "--no-state", "--cmd", "repeat add 1 arm throttle"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(out_path, "w") as out:
            mp = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  cwd=tmp_path, env=env)
        try:
            wanted = [r"Detected vehicle 1:1", r"Received (\d+) parameters",
                      r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED"]
            deadline = time.monotonic() + 40.0
            while time.monotonic() < deadline:
                text = out_path.read_text()
                if all(re.search(w, text) for w in wanted):
                    break
                assert mp.poll() is None, text
                time.sleep(0.2)
            text = out_path.read_text()
            for w in wanted:
                assert re.search(w, text), f"{w!r} not in MAVProxy output:\n{text}"
            n_params = int(re.search(r"Received (\d+) parameters", text).group(1))
            assert n_params >= 10
            log = plant.stderr()
            assert re.search(r"gcs link: command 400 from 255/\d+ -> result 0", log), log
            assert "Armed" in log
        finally:
            mp.terminate()
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
                mp.wait(5)


class Streamer(threading.Thread):
    """An offboard client streaming zero-acceleration setpoints at 25 Hz (real time)."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.client, self.stop = PlantClient(port), threading.Event()

    def run(self):
        while not self.stop.is_set():
            self.client.setpoint(0, (0.0, 0.0, 0.0))
            self.client.collect(0.04)

    def close(self):
        self.stop.set()
        self.join(5)
        self.client.close()


def wait_for(path: Path, pattern: str, proc, start: int = 0, timeout: float = 20.0) -> int:
    """Wait until ``pattern`` appears in the file after offset ``start``; the end of its match."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = re.search(pattern, path.read_text()[start:])
        if found:
            return start + found.end()
        assert proc.poll() is None, path.read_text()
        time.sleep(0.1)
    raise AssertionError(f"{pattern!r} not in MAVProxy output:\n{path.read_text()}")


@pytest.mark.skipif(not os.path.exists(MAVPROXY), reason="mavproxy.py not installed")
def test_mavproxy_px4_modes_arming_and_log_tools(tmp_path):
    """MAVProxy's command line: PX4 mode names on its prompt, offboard refused until setpoints
    stream, accepted then, arm, hold (LOITER), force disarm, SYSTEM_TIME; mavflightmodes names the
    modes of the tlog MAVProxy wrote.

    Modes are switched with ``long DO_SET_MODE 29 MAIN SUB`` (what pymavlink's px4_map holds for
    OFFBOARD and LOITER): MAVProxy 1.8.75's ``mode OFFBOARD`` hands px4_map's tuple to
    ``mavutil.set_mode``, which packs it as a float and fails in MAVProxy ("required argument is
    not a float") for any PX4 vehicle, before anything is sent."""
    out_path, tlog = tmp_path / "mavproxy.out", tmp_path / "flight.tlog"
    with PlantProcess() as plant:
        cmd = [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{plant.gcs_port}", f"--logfile={tlog}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(out_path, "w") as out:
            mp = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.PIPE, cwd=tmp_path,
                                  env=env, text=True)
        streamer = Streamer(plant.offboard_port)

        def say(line: str) -> None:
            assert mp.stdin is not None
            mp.stdin.write(line + "\n")
            mp.stdin.flush()

        try:
            at = wait_for(out_path, r"Received \d+ parameters", mp)
            assert "LOITER>" in out_path.read_text()  # the prompt names PX4's Hold
            say("long DO_SET_MODE 29 6 0")
            at = wait_for(out_path, r"DO_SET_MODE: TEMPORARILY_REJECTED", mp, at)
            streamer.start()
            time.sleep(1.0)
            say("long DO_SET_MODE 29 6 0")
            at = wait_for(out_path, r"DO_SET_MODE: ACCEPTED", mp, at)
            at = wait_for(out_path, r"OFFBOARD>", mp, at)
            say("arm throttle")
            at = wait_for(out_path, r"COMPONENT_ARM_DISARM: ACCEPTED", mp, at)
            say("long DO_SET_MODE 29 4 3")
            at = wait_for(out_path, r"DO_SET_MODE: ACCEPTED", mp, at)
            at = wait_for(out_path, r"LOITER>", mp, at)
            say("time")
            time.sleep(1.0)
            say("disarm force")
            at = wait_for(out_path, r"COMPONENT_ARM_DISARM: ACCEPTED", mp, at)
            time.sleep(1.5)  # a heartbeat of the disarmed vehicle into the log
        finally:
            streamer.close()
            mp.terminate()
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
                mp.wait(5)
    text = out_path.read_text()
    assert "No SYSTEM_TIME time available" not in text and "fence" not in text.lower(), text
    modes = subprocess.run([sys.executable, str(Path(MAVPROXY).parent / "mavflightmodes.py"), str(tlog)],
                           capture_output=True, text=True, timeout=60).stdout
    for name in ("LOITER", "OFFBOARD"):
        assert re.search(rf"^{name}\s", modes, re.M), modes
    assert "Mode(" not in modes, modes
    # GPS_RAW_INT makes the flight visible to the GPS-based tools: time in air and a track.
    tools = Path(MAVPROXY).parent
    air = subprocess.run([sys.executable, str(tools / "mavflighttime.py"), str(tlog)], capture_output=True, text=True,
                         timeout=60).stdout
    seconds = re.search(r"Total time in air: (\d+):(\d+)", air)
    assert seconds and 60 * int(seconds[1]) + int(seconds[2]) >= 1, air
    subprocess.run([sys.executable, str(tools / "mavtogpx.py"), str(tlog)], capture_output=True, timeout=60, check=True)
    gpx = Path(f"{tlog}.gpx").read_text()
    assert gpx.count("<trkpt") >= 5, gpx[:500]
