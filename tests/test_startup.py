"""Start and end of the processes: what ``--help`` imports, and the node's end when the vehicle has gone.

Benchmarks time them (``tools/bench_sitl.py``); these tests hold the structure that makes them fast:
no command's ``--help`` imports the numerics, MAVLink's dialect, Zenoh or Foxglove (numba and scipy
cost more than half a second each, numpy and pymavlink's dialect about 0.1 s together), and a node
whose vehicle vanished after touchdown does not wait for its disarm.
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.plant import PlantClient, PlantProcess

from mavguide.cli.main import SUBCOMMANDS
from mavguide.launcher import child_env
from mavguide.mavlink.dialect import mavlink

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "scipy", "distributed", "matplotlib", "numpy", "pymavlink", "zenoh", "foxglove")

PROBE = """
import sys
from mavguide.cli.main import main
try:
    main([{command!r}, "--help"])
except SystemExit:
    pass
print("LOADED", " ".join(sorted(name for name in {heavy!r} if name in sys.modules)))
"""


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_help_imports_nothing_heavy(command):
    out = subprocess.run([sys.executable, "-c", PROBE.format(command=command, heavy=HEAVY)], capture_output=True,
                         text=True, timeout=60, env=child_env(), cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "usage:" in out.stdout
    loaded = out.stdout.strip().splitlines()[-1].removeprefix("LOADED").split()
    assert loaded == [], f"mavguide {command} --help imports {loaded}"


def test_the_light_names_of_the_command_lines_match_their_registries():
    """The choices ``--help`` offers without loading a module are the ones that module takes."""
    from mavguide import defaults
    from mavguide.guidance.planning.algorithm1 import PlanOptions
    from mavguide.model.perturbation import WIND_MODELS
    from plant_sim.identity import IDENTITIES

    assert sorted(IDENTITIES) == sorted(defaults.AUTOPILOTS)
    assert tuple(WIND_MODELS) == defaults.WIND_MODEL_NAMES
    assert PlanOptions().integration == defaults.PLAN_INTEGRATION


def test_node_ends_at_once_when_the_vehicle_is_gone_after_touchdown():
    """The vehicle (no auto-disarm) vanishes after its touchdown report: the node judges the landing
    and exits at its blind timeout, not after the wait for a disarm that will not come."""
    plant_args = ["--lockstep", "--disarm-land", "0", "--r0", "0", "0", "9000", "--v0", "0", "0", "-400"]
    with PlantProcess(plant_args) as plant:
        node = subprocess.Popen([sys.executable, "-m", "mavguide", "node", "--mavlink",
                                 f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env(), cwd=ROOT)
        try:
            deadline = time.monotonic() + 240
            while not plant.stdout().strip() and node.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.2)  # the touchdown report reaches the node
            plant.proc.kill()
            gone = time.monotonic()
            out, err = node.communicate(timeout=30)
            waited = time.monotonic() - gone
        finally:
            if node.poll() is None:
                node.kill()
                node.wait()
    summary = json.loads(out.strip().splitlines()[-1])
    assert node.returncode == 0 and summary["landed"] and summary["eps_source"] == "vehicle", err[-2000:]
    assert waited < 1.5, f"the node waited {waited:.2f} s for a vehicle that had gone (END_WAIT is 3 s)"


#: A ``sitecustomize`` for the processes under test: says on stderr when ``gc.freeze`` runs.
FREEZE_PROBE = """
import gc, sys
_freeze = gc.freeze
def freeze():
    _freeze()
    sys.stderr.write(f"GC-FROZEN {gc.get_freeze_count()}\\n")
    sys.stderr.flush()
gc.freeze = freeze
"""


def test_plant_and_node_keep_their_loaded_stack_out_of_the_collector(tmp_path, monkeypatch):
    """Once loaded, both processes freeze what they hold (the stack, numba's kernels) out of the cyclic
    collector: a full collection of it stalls the loop for 40-90 ms, mid-flight and at random."""
    (tmp_path / "sitecustomize.py").write_text(FREEZE_PROBE)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    env = child_env()
    plant = PlantProcess(["--lockstep", "--r0", "0", "0", "2000", "--v0", "0", "0", "-100"])
    with plant:
        node = subprocess.run([sys.executable, "-m", "mavguide", "node", "--mavlink",
                               f"udpin:127.0.0.1:{plant.offboard_port}", "--json", "--no-telemetry"],
                              capture_output=True, text=True, env=env, cwd=ROOT, timeout=240)
        plant_log = plant.stderr()
    assert node.returncode == 0, node.stderr[-2000:]
    frozen = [int(line.split()[1]) for line in node.stderr.splitlines() if line.startswith("GC-FROZEN")]
    assert frozen and frozen[0] > 10_000, "the node does not freeze its loaded stack"
    frozen = [int(line.split()[1]) for line in plant_log.splitlines() if line.startswith("GC-FROZEN")]
    assert frozen and frozen[0] > 10_000, "the plant does not freeze its loaded stack"


def test_the_plant_talks_before_its_kernels_load():
    """The plant's first HEARTBEAT and frame go out, and it answers, before numba is imported: its
    kernels load in the background (``-X importtime`` writes each import to the same stderr as its log)."""
    plant = PlantProcess(["--lockstep"], loaded=False)
    plant.args[1:1] = ["-X", "importtime"]
    with plant:
        gcs = PlantClient(plant.gcs_port)
        try:
            assert gcs.recv("HEARTBEAT", timeout=60) is not None
            ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=10)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            deadline = time.monotonic() + 120
            while "kernels loaded" not in plant.stderr() and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            gcs.close()
        lines = plant.stderr().splitlines()
    numba = next(k for k, line in enumerate(lines) if line.startswith("import time:") and line.endswith("| numba"))
    first = next(k for k, line in enumerate(lines) if "first frame sent" in line)
    loaded = next(k for k, line in enumerate(lines) if "kernels loaded" in line)
    assert first < numba < loaded, "the plant imported numba before its first frame"
