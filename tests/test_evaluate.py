"""The true-dynamics evaluator against an independent fixed-step integrator."""
from itertools import pairwise

import numpy as np
import pytest

from mavguide.guidance.planning.algorithm1 import plan_landing
from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import Environment, perturbation
from mavguide.truth.evaluate import evaluate_control, evaluate_plan, simulate
from mavguide.truth.integrate import METHODS, STATUS_END, STATUS_FAILED, STATUS_TOUCHDOWN, integrate
from mavguide.truth.laws import ThrustLaw

R0, V0 = np.array([300.0, -200.0, 9000.0]), np.array([-30.0, 20.0, -400.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def rk4_with_gusts(a0, a1, T, env, steps_per_second=400):
    """Classic RK4 on a grid that contains every gust switch (independent of DOP853)."""
    breaks = np.concatenate([[0.0], env.gusts.switches_between(0, T), [T]])
    y = np.concatenate([R0, V0])
    for start, end in pairwise(breaks):
        w = env.gusts.at(0.5 * (start + end))
        n = max(1, int(np.ceil((end - start) * steps_per_second)))
        h = (end - start) / n

        def rhs(t, y, w=w):
            return np.concatenate([y[3:], perturbation(y[:3], y[3:], w) - (a0 + a1 * t)])

        t = start
        for _ in range(n):
            k1 = rhs(t, y)
            k2 = rhs(t + h / 2, y + h / 2 * k1)
            k3 = rhs(t + h / 2, y + h / 2 * k2)
            k4 = rhs(t + h, y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
    return y


def test_evaluator_matches_rk4_across_gust_switches():
    gusts = GustProfile([5.0, 17.3, 30.0], [[0, 0], [10, -10], [-8, 3], [4, 9]])
    env = Environment(gusts=gusts)
    plan = plan_landing(R0, V0, RF, VF, env)
    ev = evaluate_plan(plan, RF, VF, env)
    y = rk4_with_gusts(plan.a0, plan.a1, plan.T, env)
    assert ev.r_T == pytest.approx(y[:3], abs=2e-6)
    assert ev.v_T == pytest.approx(y[3:], abs=2e-7)
    assert ev.eps_r == pytest.approx(np.linalg.norm(y[:3] - RF), abs=3e-6)
    assert ev.eps_r_xyz == pytest.approx(np.abs(y[:3] - RF), abs=2e-6)


def test_zero_time_and_samples():
    env = Environment()
    y, samples = simulate(lambda t: np.zeros(3), 2.0, R0, V0, env, t_eval=[0.0, 1.0, 2.0])
    assert samples.shape == (3, 6)
    assert samples[0] == pytest.approx(np.concatenate([R0, V0]))
    assert samples[-1] == pytest.approx(y)
    ev = evaluate_control(1e-9, np.zeros(3), np.zeros(3), R0, V0, R0, V0, env)
    assert ev.eps_r < 1e-6 and ev.eps_v < 1e-6


# ------------------------------------------------------------ the one truth integrator
GUSTS = GustProfile([0.7, 1.9, 3.1, 12.4], [[0, 0], [10, -10], [-8, 3], [4, 9], [-2, -6]])
DROP_R0, DROP_V0 = np.array([5.0, -3.0, 60.0]), np.array([4.0, 2.0, -6.0])
DROP_LAW = ThrustLaw.linear([0.1, -0.2, 8.0], [0.05, -0.02, 0.1])


def test_truth_methods_agree_on_a_linear_law_with_gust_switches_and_touchdown():
    env = Environment(gusts=GUSTS)
    fast = integrate(env, DROP_LAW, (0.0, 30.0), DROP_R0, DROP_V0)
    ref = integrate(env, DROP_LAW, (0.0, 30.0), DROP_R0, DROP_V0, method="dop853", rtol=1e-13, atol=1e-12)
    assert fast.touchdown and ref.touchdown and fast.status == ref.status == STATUS_TOUCHDOWN
    assert GUSTS.t[2] < fast.t < GUSTS.t[3]  # three switches flown through, then the ground
    assert fast.r[2] == ref.r[2] == 0.0
    # Measured: 7e-15 s, 5e-12 m, 6e-13 m/s.
    assert abs(fast.t - ref.t) <= 1e-12
    assert np.max(np.abs(fast.r - ref.r)) <= 1e-10 and np.max(np.abs(fast.v - ref.v)) <= 1e-10


def test_truth_methods_agree_on_a_plan_without_the_ground_stop():
    env = Environment(gusts=generate_gusts("any", 8))
    plan = plan_landing(R0, V0, RF, VF, env, t0=2.5)
    fast = evaluate_plan(plan, RF, VF, env)
    ref = evaluate_plan(plan, RF, VF, env, method="dop853", rtol=1e-13, atol=1e-12)
    # Measured: 4e-11 m and 7e-13 m/s, far below the plan's own error (2e-8 m).
    assert fast.r_T == pytest.approx(ref.r_T, abs=1e-9)
    assert fast.v_T == pytest.approx(ref.v_T, abs=1e-10)


def test_samples_are_the_states_of_separate_integrations():
    env = Environment(gusts=GUSTS)
    times = [0.0, 0.5, 1.2, 2.0]
    res = integrate(env, DROP_LAW, (0.0, 2.0), DROP_R0, DROP_V0, t_eval=times)
    assert res.samples.shape == (4, 6) and res.status == STATUS_END
    for t, row in zip(times[1:], res.samples[1:], strict=True):
        alone = integrate(env, DROP_LAW, (0.0, t), DROP_R0, DROP_V0)
        np.testing.assert_allclose(row, np.concatenate([alone.r, alone.v]), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(res.samples[0], np.concatenate([DROP_R0, DROP_V0]))


def test_bad_method_or_law_is_refused_and_a_bad_state_reported():
    env = Environment()
    with pytest.raises(ValueError, match="unknown integration method"):
        integrate(env, DROP_LAW, (0.0, 1.0), DROP_R0, DROP_V0, method="euler")
    with pytest.raises(ValueError, match="dop853"):
        integrate(env, ThrustLaw.of(lambda s: np.zeros(3)), (0.0, 1.0), DROP_R0, DROP_V0)
    for method in METHODS:
        res = integrate(env, ThrustLaw(), (0.0, 0.1), [0.0, 0.0, 5.0e4], np.zeros(3), method=method)
        assert res.status == STATUS_FAILED and not res.success
