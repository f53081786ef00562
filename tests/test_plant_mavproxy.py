"""MAVProxy (headless) as the ground station of plant_sim: it detects the vehicle,
downloads the parameters and gets its arm command acknowledged."""
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from plant_sim.harness import PlantProcess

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
