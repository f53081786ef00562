"""Several vehicles on one host, PX4 SITL style: ``plant-sim --instance I`` is system 1 + I with
its own offboard link and AUTOPILOT_VERSION uid; each is landed by its own guidance node, all at
once, while one MAVProxy on the shared ground-station port watches them all."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.plant import REPO_ROOT, PlantProcess

from mavguide.launcher import child_env, free_udp_port

pytestmark = [pytest.mark.timeout(420), pytest.mark.slow, pytest.mark.integration]

VEHICLES = 4
MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
# A different start for each vehicle (inside the paper's box), so a crossed link would show.
STARTS = [(("300", "-200", "9000"), ("-30", "20", "-400")), (("-500", "400", "8500"), ("40", "-10", "-350")),
          (("800", "800", "9500"), ("-60", "-60", "-450")), (("-900", "-300", "8200"), ("80", "30", "-320"))]


def start_node(port: int, sysid: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--sysid", str(sysid),
           "--json", "--quiet", "--no-telemetry", "--connect-timeout", "60"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env(),
                            cwd=REPO_ROOT)


@pytest.mark.skipif(not os.path.exists(MAVPROXY), reason="mavproxy.py not installed")
def test_four_instances_land_at_once_with_their_own_nodes(tmp_path):
    gcs_port = free_udp_port()
    mp_out = tmp_path / "mavproxy.out"
    with open(mp_out, "w") as out:
        mavproxy = subprocess.Popen([sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{gcs_port}", "--daemon",
                                     "--non-interactive", "--no-state"], stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, cwd=tmp_path, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    plants = []
    nodes: list[subprocess.Popen] = []
    t0 = time.monotonic()
    try:
        for i, (r0, v0) in enumerate(STARTS[:VEHICLES]):
            # Local ports ephemeral (not PX4's 18570 + I): the test shares its host with others.
            plant = PlantProcess(["--instance", str(i), "--gcs-local-port", "0", "--offboard-local-port", "0",
                                  "--lockstep", "--exit-on-touchdown", "--r0", *r0, "--v0", *v0], gcs_port=gcs_port)
            plants.append(plant.start())
            nodes.append(start_node(plant.offboard_port, 1 + i))
        results = []
        for i, (plant, node) in enumerate(zip(plants, nodes, strict=True)):
            out, err = node.communicate(timeout=360)
            assert node.returncode == 0, f"node {i}: {err[-2000:]}"
            plant.proc.wait(timeout=30)
            results.append((json.loads(out.strip().splitlines()[-1]),
                            json.loads(plant.stdout().strip().splitlines()[-1]), plant.stderr()))
        wall = time.monotonic() - t0
    finally:
        for node in nodes:
            if node.poll() is None:
                node.kill()
                node.wait(5)
        for plant in plants:
            plant.stop()
        mavproxy.terminate()
        try:
            mavproxy.wait(10)
        except subprocess.TimeoutExpired:
            mavproxy.kill()
            mavproxy.wait(5)
    print(f"{VEHICLES} vehicles landed in {wall:.1f} s wall")
    seen = mp_out.read_text()
    for i, (summary, touchdown, log) in enumerate(results):
        assert summary["landed"] and touchdown["event"] == "touchdown", (i, summary)
        assert touchdown["eps_r"] < 1e-3 and touchdown["eps_v"] < 5e-3, (i, touchdown)
        assert summary["eps_r"] == pytest.approx(touchdown["eps_r"], rel=1e-5, abs=1e-9)  # its own vehicle's report
        assert f"sysid {1 + i}, instance {i}" in log
        # No cross-talk: every command this vehicle answered came from the node (245), none refused as foreign.
        sources = set(re.findall(r"offboard link: command \d+ from (\d+)/\d+", log))
        assert sources == {"245"}, (i, sources)
        assert f"Detected vehicle {1 + i}:1" in seen, seen[-3000:]
