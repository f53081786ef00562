"""Algorithm 1: convergence per scenario, options, warm starts, failures."""
import numpy as np
import pytest

from mavguide.guidance.planning.algorithm1 import (
    STATUS_CONVERGED,
    STATUS_FAILED,
    STATUS_ITERATION_LIMIT,
    PlanOptions,
    plan_landing,
)
from mavguide.guidance.planning.linear import autonomous_time
from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import Environment
from mavguide.truth.evaluate import evaluate_plan

R0, V0 = np.array([300.0, -200.0, 9000.0]), np.array([-30.0, 20.0, -400.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


@pytest.mark.parametrize("scenario", ["none", "uni", "any"])
def test_converges_with_small_true_dynamics_error(scenario):
    env = Environment(gusts=generate_gusts(scenario, seed=5))
    plan = plan_landing(R0, V0, RF, VF, env)
    assert plan.status == STATUS_CONVERGED, plan.message
    assert plan.iterations < 50
    assert 40.0 < plan.T < 50.0
    ev = evaluate_plan(plan, RF, VF, env)
    assert ev.eps_r < 2e-3 and ev.eps_v < 1e-4
    # The plan's own model lands exactly where it aims.
    r, v = plan.predicted_state(plan.T)
    assert np.linalg.norm(r[0] - RF) < 1e-8 and np.linalg.norm(v[0] - VF) < 1e-9


def test_paper_variant_runs_all_iterations_and_lands_close():
    env = Environment(gusts=generate_gusts("none", 0))
    plan = plan_landing(R0, V0, RF, VF, env, PlanOptions.paper())
    assert plan.status == STATUS_ITERATION_LIMIT and plan.iterations == 50
    assert evaluate_plan(plan, RF, VF, env).eps_r < 1e-2


def test_iterations_reduce_the_error_geometrically():
    env = Environment(gusts=generate_gusts("any", 3))
    eps = [evaluate_plan(plan_landing(R0, V0, RF, VF, env, PlanOptions(N=n, tol=None)), RF, VF, env).eps_r
           for n in (1, 4, 8, 12)]
    assert eps[0] > 100.0  # the autonomous step alone misses by hundreds of metres
    assert eps[0] > eps[1] > eps[2] > eps[3]


def test_N_zero_or_one_is_the_autonomous_step():
    env = Environment()
    f0 = env.accel(np.array([0.0]), R0[None], V0[None])[0]
    for n in (0, 1):
        plan = plan_landing(R0, V0, RF, VF, env, PlanOptions(N=n))
        assert plan.iterations == 1
        assert plan.T == pytest.approx(autonomous_time(R0, V0, RF, VF, f0), rel=1e-12)


def test_switch_nodes_lower_the_error_with_gusts():
    with_nodes, without = [], []
    for seed in range(6):
        env = Environment(gusts=generate_gusts("any", seed))
        for flag, sink in ((True, with_nodes), (False, without)):
            plan = plan_landing(R0, V0, RF, VF, env, PlanOptions(M=200, integration="cubic", switch_nodes=flag))
            sink.append(evaluate_plan(plan, RF, VF, env).eps_r)
    assert np.mean(with_nodes) < 0.5 * np.mean(without)


@pytest.mark.parametrize("integration, order", [("linear", 2), ("cubic", 4)])
def test_error_falls_with_the_order_of_the_integration(integration, order):
    # Windless: f is smooth along the whole flight (with gusts the pieces between
    # switches are short and M = 125 is not yet asymptotic for the cubic).
    env = Environment()
    eps = [evaluate_plan(plan_landing(R0, V0, RF, VF, env, PlanOptions(M=m, tol=1e-13, integration=integration)),
                         RF, VF, env).eps_r for m in (125, 250, 500)]
    # Halving the node spacing divides the error by 2^order.
    assert eps[0] / eps[1] == pytest.approx(2.0**order, rel=0.25)
    assert eps[1] / eps[2] == pytest.approx(2.0**order, rel=0.25)


def test_default_beats_the_paper_variant_by_orders_of_magnitude():
    env = Environment(gusts=generate_gusts("any", 4))
    paper = evaluate_plan(plan_landing(R0, V0, RF, VF, env, PlanOptions.paper()), RF, VF, env).eps_r
    ours = evaluate_plan(plan_landing(R0, V0, RF, VF, env), RF, VF, env).eps_r
    assert ours < 1e-6 < 1e-3 < paper


def test_warm_start_from_the_plan_itself_agrees_with_a_cold_start():
    env = Environment(gusts=generate_gusts("any", 9))
    plan = plan_landing(R0, V0, RF, VF, env)
    t_now = 12.0
    r_now, v_now = plan.predicted_state(t_now)
    cold = plan_landing(r_now[0], v_now[0], RF, VF, env, t0=t_now)
    warm = plan_landing(r_now[0], v_now[0], RF, VF, env, t0=t_now, warm_start=plan)
    assert warm.success and cold.success
    assert warm.iterations < cold.iterations
    assert warm.T == pytest.approx(cold.T, rel=1e-6)
    assert warm.T == pytest.approx(plan.T - t_now, rel=1e-4)


def test_options_are_validated():
    with pytest.raises(ValueError):
        PlanOptions(M=1)
    with pytest.raises(ValueError):
        PlanOptions(tol=0.0)
    with pytest.raises(ValueError):
        PlanOptions(integration="simpson")


def test_failure_is_reported_not_raised():
    # Above 44.3 km the ISA troposphere formula has a negative base (NaN).
    plan = plan_landing([0, 0, 60_000.0], [0, 0, 300.0], RF, VF, Environment())
    assert plan.status == STATUS_FAILED and not plan.success
    assert "not finite" in plan.message or "non-finite" in plan.message
    assert np.isnan(plan.T)


def test_a_failed_iteration_returns_no_plan():
    # Falling at 400 m/s from 300 m: the optimal-time root is lost during the iterations.
    plan = plan_landing([0, 0, 300.0], [0, 0, -400.0], RF, VF, Environment())
    assert plan.status == STATUS_FAILED and not plan.success
    assert "no optimal time" in plan.message
    assert np.isnan(plan.T) and np.all(np.isnan(plan.a0)) and np.isnan(plan.cost)


def test_converges_when_the_optimal_time_is_a_gust_switch():
    # Case 16 of the experiment's random-direction scenario (seed 0), gusts to 53 s: H jumps from
    # negative to positive at the switch at 44.693 s, so the plan ends there. The iterations that
    # sampled no node past the switch continued the gust before it and moved T 4 ms on, into a cycle
    # of three (change 3e-4 after 50 iterations, a landing error of 0.1 m).
    r0 = np.array([-316.1893457243774, -956.4823685524826, 8918.400346599334])
    v0 = np.array([-43.99797307244499, 75.0167796145189, -388.06327841037154])
    t = np.array([0.7648652635048453, 4.682286116997186, 7.534107770570644, 8.073010366177346,
                  8.375428566037735, 12.998622329605189, 19.48005529971993, 21.15681460121263,
                  21.443656388229712, 24.681935165130888, 30.330015291989998, 37.14461868240381,
                  42.909497282672376, 44.086993130086505, 44.6929628607585, 52.625913199177795])
    w = np.array([[-4.060486992990504, 8.446022014071872], [-9.816886058760456, 2.0133614164199685],
                  [-9.109067024413147, -6.692064482948268], [-0.8783029212234901, 7.6294098857948],
                  [-5.006397893935404, -1.9585409297154364], [5.3614938628134965, -5.690278744617842],
                  [-5.550529458235807, -2.291735656380272], [-4.8801011817157125, 1.935009170544637],
                  [2.606871482981198, 3.56206110390206], [8.705726306519793, -8.780913294894466],
                  [-0.5333285955010894, -4.705104669945344], [4.069403455542144, -9.533508442009895],
                  [-5.429179976549364, 2.183070903519326], [2.712366013897583, -6.8502145492506035],
                  [2.4296750855724536, 7.917303580691264], [9.137755028871823, -6.435896433373274],
                  [-9.27000534281313, -8.867796765579829]])
    env = Environment(gusts=GustProfile(t, w), wind_model="airspeed")
    plan = plan_landing(r0, v0, RF, VF, env)
    assert plan.status == STATUS_CONVERGED, plan.message
    assert abs(plan.T - t[14]) < 1e-9
    ev = evaluate_plan(plan, RF, VF, env)
    assert ev.eps_r < 1e-6 and ev.eps_v < 1e-7
