"""The two wind models (push, airspeed): the compiled formula against an independent one, the
analytic Jacobians against finite differences, the true-dynamics RK4 against an independent
integration, Algorithm 1 and the split reference under the airspeed model, and the flags."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.guidance.planning.algorithm1 import PlanOptions, plan_landing
from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import Environment, perturbation, perturbation_jacobians
from mavguide.model.vehicle import FALCON9
from mavguide.reference.bvp import solve_reference_split
from mavguide.truth.dynamics import VECTOR, Dynamics, ThrustLaw
from mavguide.truth.evaluate import evaluate_plan

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("push", "airspeed")
R0, V0 = np.array([300.0, -200.0, 9000.0]), np.array([-30.0, 20.0, -400.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def independent_f(r, v, w, model):
    """f from docs/design.md section 3, written again from the constants of the paper."""
    m, cd, areas = 1.39e5, 0.82, np.array([110.16, 110.16, 10.52])
    rho = 1.225 * (1.0 - 0.0065 * r[2] / 288.15) ** (9.80665 / (0.0065 * 287.1) - 1.0)
    k = cd / (2.0 * m)
    if model == "airspeed":
        u = v - np.array([w[0], w[1], 0.0])
        aero = -k * rho * np.linalg.norm(u) * areas * u
    else:
        aero = -k * rho * np.linalg.norm(v) * areas * v
        aero[:2] += k * rho * areas[:2] * np.abs(w) * w
    return aero + np.array([0.0, 0.0, -3.986004418e14 / (6.371e6 + r[2]) ** 2])


@pytest.mark.parametrize("model", MODELS)
def test_compiled_formula_matches_an_independent_one(model):
    rng = np.random.default_rng(4)
    for _ in range(50):
        r = np.array([0.0, 0.0, rng.uniform(0.0, 11000.0)])
        v, w = rng.uniform(-500, 500, 3), rng.uniform(-10, 10, 2)
        assert np.allclose(perturbation(r, v, w, wind_model=model), independent_f(r, v, w, model),
                           rtol=1e-12, atol=1e-12)


def test_airspeed_model_magnitudes_and_calm_agreement():
    # Calm: both models are the still-air drag.
    r, v = np.array([0.0, 0.0, 3000.0]), np.array([5.0, -3.0, -200.0])
    assert np.array_equal(perturbation(r, v, [0.0, 0.0], wind_model="push"),
                          perturbation(r, v, [0.0, 0.0], wind_model="airspeed"))
    # A 10 m/s crosswind at 400 m/s descent, sea level: ~1.6 m/s^2 sideways (the push: ~0.04).
    side = perturbation([0, 0, 0], [0, 0, -400], [10, 0], wind_model="airspeed")[0]
    push = perturbation([0, 0, 0], [0, 0, -400], [10, 0], wind_model="push")[0]
    assert 1.5 < side < 1.7 and 0.03 < push < 0.05


def test_unknown_wind_model_is_a_value_error():
    with pytest.raises(ValueError, match="unknown wind model 'storm'"):
        Environment(wind_model="storm")
    with pytest.raises(ValueError, match="push, airspeed"):
        perturbation(R0, V0, [0, 0], wind_model="Push")


@pytest.mark.parametrize("model", MODELS)
def test_jacobians_match_central_differences(model):
    rng = np.random.default_rng(5)
    n = 40
    r = np.column_stack([rng.uniform(-1e3, 1e3, n), rng.uniform(-1e3, 1e3, n), rng.uniform(0, 10000, n)])
    v = rng.uniform(-400, 400, (n, 3))
    w = rng.uniform(-10, 10, (n, 2))
    dfdr, dfdv = perturbation_jacobians(r, v, w, FALCON9, model)
    for j, h in enumerate((1.0, 1.0, 0.5)):
        e = np.eye(3)[j] * h
        num = (perturbation(r + e, v, w, wind_model=model) - perturbation(r - e, v, w, wind_model=model)) / (2 * h)
        assert np.allclose(dfdr[:, :, j], num, rtol=1e-6, atol=1e-12)
    for j in range(3):
        e = np.eye(3)[j] * 1e-3
        num = (perturbation(r, v + e, w, wind_model=model) - perturbation(r, v - e, w, wind_model=model)) / 2e-3
        assert np.allclose(dfdv[:, :, j], num, rtol=1e-6, atol=1e-10)


def test_airspeed_jacobian_where_the_vehicle_moves_with_the_air():
    # v = w: the drag is O(|v - w|^2), so its derivative is exactly zero there.
    r, w = np.array([[0.0, 0.0, 2000.0]]), np.array([[6.0, -8.0]])
    v = np.array([[6.0, -8.0, 0.0]])
    dfdr, dfdv = perturbation_jacobians(r, v, w, FALCON9, "airspeed")
    assert np.all(np.isfinite(dfdv)) and np.all(dfdv == 0.0)
    assert np.isfinite(dfdr).all() and dfdr[0, 2, 2] > 0.0  # gravity's slope alone
    h = 1e-6
    for j in range(3):
        e = np.eye(3)[j] * h
        num = (perturbation(r, v + e, w, wind_model="airspeed")
               - perturbation(r, v - e, w, wind_model="airspeed")) / (2 * h)
        assert np.abs(num).max() < 1e-9


def independent_flight(r0, v0, thrust, gusts: GustProfile, t_end, model):
    """The true dynamics by scipy's DOP853 on the independent f, restarted at every switch."""
    edges = [0.0, *gusts.switches_between(0.0, t_end), t_end]
    y = np.concatenate([r0, v0])
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        w = gusts.at(np.array(0.5 * (a + b)))

        def rhs(_t, s, w=w):
            return np.concatenate([s[3:], independent_f(s[:3], s[3:], w, model) + thrust])
        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-10).y[:, -1]
    return y


@pytest.mark.parametrize("model", MODELS)
def test_truth_rk4_matches_an_independent_integration(model):
    gusts = generate_gusts("any", seed=3)
    thrust = np.array([0.3, -0.2, 12.0])
    dyn = Dynamics(gusts=gusts, wind_model=model)
    t, r, v = 0.0, R0.copy(), V0.copy()
    for _ in range(20 * 50):  # 20 s at 50 Hz, the plant's steps
        res = dyn.step(t, r, v, 0.02, ThrustLaw(VECTOR, thrust))
        t, r, v = res.t, res.r, res.v
    y = independent_flight(R0, V0, thrust, gusts, t, model)
    assert np.abs(r - y[:3]).max() < 1e-4 and np.abs(v - y[3:]).max() < 1e-5
    other = independent_flight(R0, V0, thrust, gusts, t, "push" if model == "airspeed" else "airspeed")
    assert np.abs(r - other[:3]).max() > 1.0  # the two models are told apart


def test_algorithm1_and_the_split_reference_under_the_airspeed_model():
    env = Environment(gusts=generate_gusts("any", seed=2), wind_model="airspeed")
    plan = plan_landing(R0, V0, RF, VF, env, PlanOptions())
    assert plan.success
    ev = evaluate_plan(plan, RF, VF, env)
    assert ev.eps_r < 1e-5 and ev.eps_v < 1e-5
    # The same control flown in the independent dynamics lands there too.
    y_T = independent_flight_control(plan, env.gusts)
    assert np.linalg.norm(y_T[:3] - RF) < 1e-4
    ref = solve_reference_split(R0, V0, RF, VF, env, T_expected=plan.T)
    assert ref.success, ref.message
    # Here the optimum ends 1.5 s before Algorithm 1's T, across a gust switch (H(T) jumps there
    # and has a root on either side): Algorithm 1 pays for the later root, but little.
    assert 0.0 <= plan.cost / ref.cost - 1.0 < 0.01


def independent_flight_control(plan, gusts):
    edges = [0.0, *gusts.switches_between(0.0, plan.T), plan.T]
    y = np.concatenate([R0, V0])
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        w = gusts.at(np.array(0.5 * (a + b)))

        def rhs(t, s, w=w):
            a_c = -(plan.a0 + plan.a1 * t)
            return np.concatenate([s[3:], independent_f(s[:3], s[3:], w, "airspeed") + a_c])
        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-10).y[:, -1]
    return y


@pytest.mark.parametrize("command", [
    ["plan", "--r0", "0", "0", "9000", "--v0", "0", "0", "-400"], ["experiment", "--out", "x"], ["node"],
    ["plant-sim"], ["demo"],
])
def test_unknown_wind_model_flag_is_one_line_and_exit_2(command, tmp_path):
    out = subprocess.run([sys.executable, "-m", "mavguide", *command, "--wind-model", "storm"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "--wind-model" in lines[0] and "storm" in lines[0]


def test_plan_reports_its_wind_model_and_solves_with_the_split_reference():
    import json

    case = ["--r0", "300", "-200", "9000", "--v0", "-30", "20", "-400", "--wind", "any", "--seed", "3", "--json"]
    run = [sys.executable, "-m", "mavguide", "plan", *case]
    alg1 = json.loads(subprocess.run([*run, "--wind-model", "airspeed"], capture_output=True, text=True,
                                     timeout=120, cwd=ROOT).stdout)
    assert alg1["wind_model"] == "airspeed" and alg1["eps_r"] < 1e-5
    split = json.loads(subprocess.run([*run, "--wind-model", "airspeed", "--solver", "bvp-split"],
                                      capture_output=True, text=True, timeout=240, cwd=ROOT).stdout)
    assert split["solver"] == "bvp-split" and split["status"] == 0 and split["success"]
    assert 0.0 <= alg1["cost"] / split["cost"] - 1.0 < 0.02
