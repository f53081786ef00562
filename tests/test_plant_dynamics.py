"""plant_sim.dynamics: accuracy per step, gust restarts, touchdown, thrust limit."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.gusts import GustProfile, generate_gusts
from mavguide.physics import FALCON9, perturbation
from plant_sim.dynamics import COAST, HOLD, VECTOR, Dynamics, ThrustLaw, touchdown_errors

pytestmark = pytest.mark.timeout(60)

R0 = np.array([300.0, -200.0, 9000.0])
V0 = np.array([-30.0, 20.0, -400.0])
DT = 0.02


def reference(t0, y0, t1, thrust, gusts):
    """One tight solve over [t0, t1] with the given constant thrust, split at switches."""
    cuts = [t0, *gusts.switches_between(t0, t1).tolist(), t1]
    y = np.array(y0, dtype=float)
    for a, b in zip(cuts[:-1], cuts[1:]):
        w = gusts.at(np.asarray(0.5 * (a + b)))
        sol = solve_ivp(lambda _t, s: np.concatenate([s[3:], perturbation(s[:3], s[3:], w, FALCON9) + thrust]),
                        (a, b), y, method="Radau", rtol=1e-12, atol=1e-10)
        y = sol.y[:, -1]
    return y


def test_chain_of_steps_matches_one_long_solve():
    """200 ZOH steps (4 s, with gust switches inside steps) against one Radau solve."""
    gusts = GustProfile(np.array([0.513, 1.2345, 3.0]), np.array([[3, -2], [8, 1], [-5, 4], [0, 9.0]]))
    dyn = Dynamics(gusts=gusts)
    u = np.array([0.3, -0.2, 11.0])
    t, r, v = 0.0, R0.copy(), V0.copy()
    for _ in range(200):
        res = dyn.step(t, r, v, DT, ThrustLaw(VECTOR, u))
        t, r, v = res.t, res.r, res.v
    ref = reference(0.0, np.concatenate([R0, V0]), t, u, gusts)
    # Two different integrators (explicit DOP853 in steps vs implicit Radau in one go)
    # agree to far below a millimetre.
    assert np.max(np.abs(r - ref[:3])) < 1e-6
    assert np.max(np.abs(v - ref[3:])) < 1e-7


def test_step_splits_at_gust_switch():
    """A switch inside a step: the wind acts only after it."""
    gusts = GustProfile(np.array([0.01]), np.array([[0.0, 0.0], [10.0, 0.0]]))
    res = Dynamics(gusts=gusts).step(0.0, R0, np.zeros(3), DT, ThrustLaw(COAST))
    calm = Dynamics().step(0.0, R0, np.zeros(3), DT, ThrustLaw(COAST))
    # v was 0, so over the last 10 ms the only x force is the gust: a_w = k rho A_x w^2.
    a_w = perturbation(R0, np.zeros(3), [10.0, 0.0])[0]
    assert res.v[0] - calm.v[0] == pytest.approx(a_w * 0.01, rel=1e-3)


def test_touchdown_is_interpolated_inside_the_step():
    """Hold thrust cancels f: straight line, so touchdown is exactly at z0 / |vz|."""
    r, v = np.array([10.0, 5.0, 1.0]), np.array([2.0, -1.0, -3.0])
    dyn = Dynamics(gusts=generate_gusts("any", 1))
    t = 0.0
    for _ in range(100):
        res = dyn.step(t, r, v, DT, ThrustLaw(HOLD))
        t, r, v = res.t, res.r, res.v
        if res.touchdown:
            break
    assert res.touchdown
    assert t == pytest.approx(1.0 / 3.0, abs=1e-10)
    assert r == pytest.approx([10.0 + 2.0 / 3.0, 5.0 - 1.0 / 3.0, 0.0], abs=1e-9)
    assert v == pytest.approx([2.0, -1.0, -3.0], abs=1e-9)


def test_thrust_limit_clips_and_reports():
    dyn = Dynamics(thrust_limit=20.0)
    res = dyn.step(0.0, R0, V0, DT, ThrustLaw(VECTOR, [0.0, 0.0, 30.0]))
    free = Dynamics().step(0.0, R0, V0, DT, ThrustLaw(VECTOR, [0.0, 0.0, 20.0]))
    assert res.clipped and not free.clipped
    assert res.v == pytest.approx(free.v, abs=1e-12)


def test_touchdown_errors():
    assert touchdown_errors([3, 4, 0], [0, 0, -0.1], [0, 0, 0], [0, 0, -0.1]) == (5.0, 0.0)
