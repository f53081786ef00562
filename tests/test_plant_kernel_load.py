"""A plant whose dynamics load slowly (a busy machine: 9.6 s in one CI run) is flown all the same.

The plant loads its compiled dynamics in a thread once its first frame is out, and rejects
arming as not ready meanwhile (as PX4 does until its estimator has settled); the node retries
a temporarily rejected command until the vehicle is ready. When the plant took the arming and
its first flown step waited for the load instead, its loop stopped with it: the node heard
nothing for the whole load and gave the vehicle up after its 5 s silence timeout ("vehicle
silent for 5 s", a failed campaign run in CI).
"""
from __future__ import annotations

import json

import pytest
from support.plant import PlantClient, PlantProcess
from test_node import run_node

from mavguide.mavlink.dialect import mavlink

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

LOAD_S = 7.0  # longer than the node's silence timeout (5 s)

#: Runs the plant with its dynamics' load taking LOAD_S longer.
SLOW_LOAD = f"""
import sys, time
from plant_sim import kernels
load = kernels.KernelLoad._load
def slow(self):
    time.sleep({LOAD_S})
    load(self)
kernels.KernelLoad._load = slow
from mavguide.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def _slow_plant(*args: str) -> PlantProcess:
    plant = PlantProcess(list(args), loaded=False)
    plant.args[1:3] = ["-c", SLOW_LOAD]
    return plant


def test_a_node_flies_a_plant_whose_dynamics_load_longer_than_its_silence_timeout():
    start = ("--r0", "20", "-10", "300", "--v0", "-3", "2", "-30")
    with _slow_plant("--lockstep", "--exit-on-touchdown", *start) as plant:
        node = run_node(plant.offboard_port, timeout=150)
        plant.proc.wait(timeout=15)
        log = plant.stderr()
    assert node.returncode == 0, node.stderr[-2000:] + log[-2000:]
    assert "arm: temporarily rejected (the vehicle is not ready), retrying" in node.stderr
    assert "kernels loaded" in log and "Failsafe" not in log
    assert json.loads(node.stdout.strip().splitlines()[-1])["landed"]


def test_while_its_dynamics_load_the_plant_rejects_arming_as_not_ready_and_reports_it():
    """The rejection is PX4's: TEMPORARILY_REJECTED with a STATUSTEXT, and SYS_STATUS's PREARM_CHECK
    unhealthy (what MAVSDK's ``health.is_armable`` reads) until the vehicle can arm."""
    with _slow_plant("--lockstep") as plant:
        client = PlantClient(plant.offboard_port)
        try:
            assert client.recv("HEARTBEAT", timeout=60) is not None
            client.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            answer = client.collect(1.0, ["COMMAND_ACK", "STATUSTEXT"])
            acks = [m.result for m in answer if m.get_type() == "COMMAND_ACK"]
            texts = [m.text for m in answer if m.get_type() == "STATUSTEXT"]
            assert acks == [mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
            assert any("Arming denied" in t and "loading" in t for t in texts), texts
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            status = client.recv("SYS_STATUS", timeout=5)
            assert status is not None and not status.onboard_control_sensors_health & prearm
            plant.wait_loaded()
            ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        finally:
            client.close()
