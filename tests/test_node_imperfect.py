"""The node on an imperfect vehicle: real plant and node processes (lockstep), the node told the profile.

The blind node (the old disturbance observer on raw measurements) is the regression:
on the realistic preset it touched down at 0.2-0.6 m/s off the target speed. Told the
profile, the Kalman filter, the engine model and the raised aim point land it within
the preset's targets.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from support.plant import PlantProcess
from test_node import R0, ROOT, V0, run_node

from mavguide.launcher import child_env

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(180)]


def land(plant_args, *node_args):
    with PlantProcess(["--lockstep", "--exit-on-touchdown", "--r0", *R0, "--v0", *V0, "--wind", "any",
                       "--seed", "5", *plant_args]) as plant:
        node = run_node(plant.offboard_port, *node_args, timeout=150)
        plant.proc.wait(timeout=15)
        touchdown = json.loads(plant.stdout().strip().splitlines()[-1])
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    return node, summary, touchdown


def test_told_the_realistic_profile_the_node_lands_within_its_targets():
    node, summary, touchdown = land(["--profile", "realistic"], "--profile", "realistic")
    assert node.returncode == 0, node.stderr[-2000:]
    assert summary["landed"] and summary["terminal_steps"] > 0  # arrives above the pad, sets down
    assert touchdown["eps_r"] < 0.1 and touchdown["eps_v"] < 0.1


def test_blind_on_the_realistic_profile_the_observer_lands_worse():
    """The defect the filter fixes: the observer differentiates the noisy velocity."""
    node, _, touchdown = land(["--profile", "realistic"], "--estimator", "observer", "--profile", "realistic")
    assert touchdown["eps_v"] > 0.1


def fly_bounded(tmp_path, thrust_max: float):
    profile = tmp_path / "bounded.json"
    profile.write_text(json.dumps({"thrust_max": thrust_max}))
    return land(["--profile", str(profile)], "--profile", str(profile))


def test_a_bound_met_by_another_final_time_is_flown_inside_it(tmp_path):
    """The optimal plan from this state ends at 19.5 m/s^2; a slightly longer flight stays under 19."""
    node, summary, touchdown = fly_bounded(tmp_path, 19.0)
    assert node.returncode == 0, node.stderr[-2000:]
    assert summary["bounded_plans"] > 0 and summary["infeasible"] is False
    assert touchdown["eps_r"] < 1e-2 and touchdown["eps_v"] < 2e-2


def test_infeasible_bounds_give_an_event_and_a_summary_field(tmp_path):
    """Under 16 m/s^2 no final time brakes this descent: it is reported, and flown clipped."""
    node, summary, touchdown = fly_bounded(tmp_path, 16.0)
    assert summary["infeasible"] is True and summary["infeasible_plans"] >= 1
    assert "no landing inside the thrust bounds" in node.stderr
    assert touchdown["saturated_steps"] > 0  # the engine clipped what the plan asked


@pytest.mark.parametrize("args, needle", [
    (["--profile", "nonexistent"], "cannot read"),
    (["--estimator", "magic"], "invalid choice"),
    (["--disturbance-walk", "0"], "--disturbance-walk"),
])
def test_bad_knowledge_flags_exit_2_with_one_line(args, needle):
    out = subprocess.run([sys.executable, "-m", "mavguide", "node", *args], capture_output=True, text=True,
                         timeout=30, env=child_env(), cwd=ROOT)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def test_a_bad_profile_file_is_a_usage_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sigma_r": -1}))
    out = subprocess.run([sys.executable, "-m", "mavguide", "node", "--profile", str(bad)], capture_output=True,
                         text=True, timeout=30, env=child_env(), cwd=ROOT)
    assert out.returncode == 2 and "sigma_r must be in" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_the_node_flies_as_the_pure_law_on_the_plants_own_models():
    """Lockstep SITL and the in-process loop (tools/sim_imperfect.py: the plant's sensors, engine
    and dynamics, the guidance law, no MAVLink) land alike: the node's handling of the sensor
    delay, the engine and the step timing is the law's. What differs is MAVLink's float32.

    Regression: the node answered the frame the vehicle re-sends at arming (now stamped as
    the scenario's start) as a pre-flight frame whenever its first answer came before the
    ARM; whether it did depended on datagram timing, so two lockstep runs of one flight
    touched down 0.15 s apart."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("sim_imperfect", ROOT / "tools" / "sim_imperfect.py")
    sim = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sim)
    from mavguide.guidance.closed_loop.law import GuidanceSettings
    from plant_sim.profile import PRESETS

    r0, v0 = [350.0, -250.0, 8600.0], [25.0, -40.0, -380.0]
    estimator, engine = sim.known(PRESETS["realistic"], "auto", 0.25)
    law = sim.fly(r0, v0, PRESETS["realistic"], GuidanceSettings(estimator=estimator, engine=engine), seed=5)
    node, summary, touchdown = land(["--profile", "realistic"], "--profile", "realistic")
    assert node.returncode == 0, node.stderr[-2000:]
    assert touchdown["t"] == pytest.approx(law["t"], abs=0.021)
    assert touchdown["eps_r"] == pytest.approx(law["eps_r"], rel=0.02, abs=1e-3)
    assert touchdown["eps_v"] == pytest.approx(law["eps_v"], rel=0.02, abs=1e-3)


def test_told_the_harsh_profile_the_node_takes_the_late_altitude_from_the_first_frame():
    """The harsh preset's readings are 50 ms late, 19 m of altitude at 380 m/s down. The plant's
    first frames must be as late as the rest: readings of a vehicle that stood at its start while
    moving made the filter refuse the altitude for the whole flight (its innovation a steady 19 m),
    coast it on the velocity and end the plans 20 m above the pad."""
    node, summary, touchdown = land(["--profile", "harsh"], "--profile", "harsh")
    assert node.returncode == 0, node.stderr[-2000:]
    assert summary["landed"] and summary["measurements_refused"]["altitude"] < 10, summary
    assert touchdown["eps_r"] < 0.5 and touchdown["eps_v"] < 0.3
