"""The solve_bvp reference: convergence, optimality against Algorithm 1, failures."""
import time

import numpy as np
import pytest

from mavguide.guidance.planning.algorithm1 import plan_landing
from mavguide.model.gusts import generate_gusts
from mavguide.model.physics import Environment
from mavguide.reference.bvp import (
    STATUS_BAD_GUESS,
    STATUS_NOT_CONVERGED,
    STATUS_OK,
    STATUS_SPURIOUS,
    solve_reference,
)
from mavguide.truth.evaluate import errors_at_end, simulate

R0, V0 = np.array([300.0, -200.0, 9000.0]), np.array([-30.0, 20.0, -400.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def test_windless_reference_converges_and_is_not_more_expensive_than_alg1():
    env = Environment()
    ref = solve_reference(R0, V0, RF, VF, env)
    assert ref.status == STATUS_OK, ref.message
    assert ref.T > 0
    plan = plan_landing(R0, V0, RF, VF, env)
    # It solves the true optimum; Algorithm 1 freezes f along the trajectory.
    assert ref.cost <= plan.cost * (1 + 1e-9)
    y_T, _ = simulate(ref.control, ref.T, R0, V0, env)
    ev = errors_at_end(y_T, RF, VF)
    assert ev.eps_r < 1e-2 and ev.eps_v < 1e-3


def test_reported_cost_is_the_energy_of_the_control():
    env = Environment()
    ref = solve_reference(R0, V0, RF, VF, env)
    t = np.linspace(0, ref.T, 4001)
    a = ref.control(t)
    energy = 0.5 * np.trapezoid(np.sum(a * a, axis=1), t)
    assert energy == pytest.approx(ref.cost, rel=1e-6)


def test_gusty_case_that_misses_the_tolerance_is_flagged():
    env = Environment(gusts=generate_gusts("any", 3))
    ref = solve_reference(R0, V0, RF, VF, env, max_nodes=300)
    assert ref.status == STATUS_NOT_CONVERGED
    assert "tolerance" in ref.message
    assert not ref.success


def test_no_guess_is_reported():
    env = Environment()
    # Far above the model's range the density is NaN: no initial guess.
    ref = solve_reference([0, 0, 50_000.0], [0, 0, 10.0], RF, VF, env)
    assert ref.status == STATUS_BAD_GUESS and "non-finite" in ref.message


def test_the_spurious_negative_time_branch_is_detected():
    # Started from a negative final time, collocation settles on the T < 0 branch.
    ref = solve_reference(R0, V0, RF, VF, Environment(), T_guess=-20.0)
    assert ref.status == STATUS_SPURIOUS and not ref.usable
    assert "spurious" in ref.message and np.isnan(ref.T)


def test_split_reference_converges_in_gusts_and_is_the_optimum():
    from mavguide.reference.bvp import solve_reference_split

    env = Environment(gusts=generate_gusts("any", 3))
    plan = plan_landing(R0, V0, RF, VF, env)
    ref = solve_reference_split(R0, V0, RF, VF, env, T_expected=plan.T)
    assert ref.status == STATUS_OK, ref.message
    assert "pieces" in ref.message
    y_T, _ = simulate(ref.control, ref.T, R0, V0, env)
    ev = errors_at_end(y_T, RF, VF)
    assert ev.eps_r < 1e-6 and ev.eps_v < 1e-6
    # Algorithm 1 freezes f along its trajectory: feasible, a little above the optimum.
    assert ref.cost < plan.cost < 1.01 * ref.cost
    t = np.linspace(0, ref.T, 20001)
    a = ref.control(t)
    assert 0.5 * np.trapezoid(np.sum(a * a, axis=1), t) == pytest.approx(ref.cost, rel=1e-6)


def test_split_reference_without_gusts_is_the_plain_reference():
    from mavguide.reference.bvp import solve_reference_split

    env = Environment()
    split = solve_reference_split(R0, V0, RF, VF, env)
    plain = solve_reference(R0, V0, RF, VF, env, tol=1e-5, initial_nodes=50, max_nodes=20000)
    assert split.status == plain.status == STATUS_OK
    assert split.T == pytest.approx(plain.T, rel=1e-6) and split.cost == pytest.approx(plain.cost, rel=1e-6)


def test_split_reference_warm_start_finds_the_solution_of_the_papers_guess_in_a_second_of_cpu():
    from mavguide.reference.bvp import solve_reference_split

    env = Environment(gusts=generate_gusts("uni", 5))
    cold = solve_reference_split(R0, V0, RF, VF, env, warm_start=False)
    start = time.process_time()
    warm = solve_reference_split(R0, V0, RF, VF, env)
    cpu = time.process_time() - start
    assert cold.success and warm.success, (cold.message, warm.message)
    assert warm.cost == pytest.approx(cold.cost, rel=1e-6) and warm.T == pytest.approx(cold.T, rel=1e-6)
    # One collocation system of 12 equations with a mesh node on every switch (not 12 per piece).
    assert cpu < 3.0, f"{cpu:.2f} s of CPU"
