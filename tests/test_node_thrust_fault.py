"""The node under a thrust shortfall (issue 29): the plant's engine delivers 70 % of the thrust
commanded from 2 km on (its ``motor wrong 0.7`` fault). The node's estimator restarts on the two
sensors that disagree with its model, opens its thrust-scale state, and the estimate converges to
the true gain; the commands are scaled by it and the landing is replanned. A plant process with
``--faults`` and a node process, in lockstep."""
from __future__ import annotations

import json
import subprocess

import pytest
from conftest import MAVGUIDE, child_env, free_port
from support.plant import PlantProcess

R0 = ["120", "-80", "2500"]
V0 = ["5", "-4", "-150"]
THRUST_LOSS = [{"unit": "motor", "type": "wrong", "parameter": 0.7, "at_altitude": 2000}]


def fly(tmp_path, faults, plant_args=(), node_args=()) -> tuple[int, list[dict], str]:
    """One lockstep landing under the fault schedule; returns (node exit, its JSON lines, its stderr)."""
    schedule = tmp_path / "faults.json"
    schedule.write_text(json.dumps(faults))
    port = free_port()
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, "--faults", str(schedule),
                       *plant_args], offboard_port=port):
        node = subprocess.Popen([*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--json",
                                 "--no-telemetry", "--estimator", "kalman", *node_args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
        try:
            out, err = node.communicate(timeout=240)
        finally:
            if node.poll() is None:
                node.kill()
                node.communicate()
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return node.returncode, lines, err


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_30_percent_thrust_loss_is_estimated_and_the_landing_replanned(tmp_path):
    code, lines, err = fly(tmp_path, THRUST_LOSS)
    summary = lines[-1]
    assert code == 0 and summary["outcome"] == "landed", err[-3000:]
    assert summary["eps_r"] < 1.0 and summary["eps_v"] < 0.5
    assert abs(summary["thrust_gain"] - 0.7) < 0.02  # the estimate converged to the engine's gain
    assert summary["estimator_restarts"] >= 1
    assert "the engine delivers 7" in err and "% of the thrust commanded" in err


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_shortfall_no_bounded_landing_survives_is_aborted_with_its_cause(tmp_path):
    # The engine bounded at 21 m/s^2 delivers 55 % of it from 2 km: 11.6 m/s^2, 1.7 above gravity.
    # From there braking with all of it meets the ground at tens of m/s: no landing is left.
    nominal = tmp_path / "nominal.json"
    nominal.write_text(json.dumps({"thrust_max": 21.0}))
    faults = [{"unit": "motor", "type": "wrong", "parameter": 0.55, "at_altitude": 2000}]
    code, lines, err = fly(tmp_path, faults, plant_args=["--thrust-max", "21"], node_args=["--profile", str(nominal)])
    summary = lines[-1]
    assert code == 8 and summary["outcome"] == "aborted", err[-3000:]
    assert abs(summary["thrust_gain"] - 0.55) < 0.03
    assert summary["infeasible"] is True
    assert summary["verdict_reason"].startswith("aborted, no safe landing left: the engine delivers 5")
    assert "meets the ground at" in summary["abort_reason"]
    assert "no landing inside the thrust bounds" in err and "aborted: no safe landing left" in err
