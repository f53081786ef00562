"""The true-dynamics evaluator against an independent fixed-step integrator."""
import numpy as np
import pytest

from mavguide.guidance.algorithm1 import plan_landing
from mavguide.truth.evaluate import evaluate_control, evaluate_plan, simulate
from mavguide.model.gusts import GustProfile
from mavguide.model.physics import Environment, perturbation

R0, V0 = np.array([300.0, -200.0, 9000.0]), np.array([-30.0, 20.0, -400.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def rk4_with_gusts(a0, a1, T, env, steps_per_second=400):
    """Classic RK4 on a grid that contains every gust switch (independent of DOP853)."""
    breaks = np.concatenate([[0.0], env.gusts.switches_between(0, T), [T]])
    y = np.concatenate([R0, V0])
    for start, end in zip(breaks[:-1], breaks[1:]):
        w = env.gusts.at(0.5 * (start + end))
        n = max(1, int(np.ceil((end - start) * steps_per_second)))
        h = (end - start) / n

        def rhs(t, y):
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
