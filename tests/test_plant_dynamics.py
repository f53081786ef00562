"""mavguide.truth.dynamics: accuracy per step, gust restarts, touchdown, thrust limit.

Both integrators are tested: the compiled RK4 (default) and the former DOP853
path; the whole-flight and touchdown tests hold the RK4 path against independent
``solve_ivp`` DOP853 integrations at ``rtol = 1e-13``.
"""
import importlib
from itertools import pairwise

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import perturbation, physics_params
from mavguide.model.vehicle import FALCON9, G0, GM, ISA_EXPONENT, LAPSE, R_EARTH, RHO0, T0
from mavguide.truth.dynamics import COAST, HOLD, METHODS, VECTOR, Dynamics, ThrustLaw, touchdown_errors

# The package re-exports the vector function ``perturbation``, which shadows its submodule
# of compiled kernels of the same name: take the module itself.
_compiled = importlib.import_module("mavguide.model.perturbation")

pytestmark = pytest.mark.timeout(60)

R0 = np.array([300.0, -200.0, 9000.0])
V0 = np.array([-30.0, 20.0, -400.0])
DT = 0.02


def reference(t0, y0, t1, thrust, gusts):
    """One tight solve over [t0, t1] with the given constant thrust, split at switches."""
    cuts = [t0, *gusts.switches_between(t0, t1).tolist(), t1]
    y = np.array(y0, dtype=float)
    for a, b in pairwise(cuts):
        w = gusts.at(np.asarray(0.5 * (a + b)))
        sol = solve_ivp(lambda _t, s, w=w: np.concatenate([s[3:], perturbation(s[:3], s[3:], w, FALCON9) + thrust]),
                        (a, b), y, method="Radau", rtol=1e-12, atol=1e-10)
        y = sol.y[:, -1]
    return y


@pytest.fixture(params=METHODS)
def method(request):
    return request.param


def test_chain_of_steps_matches_one_long_solve(method):
    """200 ZOH steps (4 s, with gust switches inside steps) against one Radau solve."""
    gusts = GustProfile(np.array([0.513, 1.2345, 3.0]), np.array([[3, -2], [8, 1], [-5, 4], [0, 9.0]]))
    dyn = Dynamics(gusts=gusts, method=method)
    u = np.array([0.3, -0.2, 11.0])
    t, r, v = 0.0, R0.copy(), V0.copy()
    for _ in range(200):
        res = dyn.step(t, r, v, DT, ThrustLaw(VECTOR, u))
        t, r, v = res.t, res.r, res.v
    ref = reference(0.0, np.concatenate([R0, V0]), t, u, gusts)
    # Two different integrators (explicit RK4 or DOP853 in steps vs implicit Radau in one go)
    # agree to far below a millimetre.
    assert np.max(np.abs(r - ref[:3])) < 1e-6
    assert np.max(np.abs(v - ref[3:])) < 1e-7


def test_step_splits_at_gust_switch(method):
    """A switch inside a step: the wind acts only after it."""
    gusts = GustProfile(np.array([0.01]), np.array([[0.0, 0.0], [10.0, 0.0]]))
    res = Dynamics(gusts=gusts, method=method).step(0.0, R0, np.zeros(3), DT, ThrustLaw(COAST))
    calm = Dynamics(method=method).step(0.0, R0, np.zeros(3), DT, ThrustLaw(COAST))
    # v was 0, so over the last 10 ms the only x force is the gust: a_w = k rho A_x w^2.
    a_w = perturbation(R0, np.zeros(3), [10.0, 0.0])[0]
    assert res.v[0] - calm.v[0] == pytest.approx(a_w * 0.01, rel=1e-3)


def test_touchdown_is_interpolated_inside_the_step(method):
    """Hold thrust cancels f: straight line, so touchdown is exactly at z0 / |vz|."""
    r, v = np.array([10.0, 5.0, 1.0]), np.array([2.0, -1.0, -3.0])
    dyn = Dynamics(gusts=generate_gusts("any", 1), method=method)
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


def test_thrust_limit_clips_and_reports(method):
    dyn = Dynamics(thrust_limit=20.0, method=method)
    res = dyn.step(0.0, R0, V0, DT, ThrustLaw(VECTOR, [0.0, 0.0, 30.0]))
    free = Dynamics(method=method).step(0.0, R0, V0, DT, ThrustLaw(VECTOR, [0.0, 0.0, 20.0]))
    assert res.clipped and not free.clipped
    assert res.v == pytest.approx(free.v, abs=1e-12)


def test_touchdown_errors():
    assert touchdown_errors([3, 4, 0], [0, 0, -0.1], [0, 0, 0], [0, 0, -0.1]) == (5.0, 0.0)


# ----------------------------------------------------------------------------- RK4 path
def test_kernel_perturbation_equals_the_physics_model():
    rng = np.random.default_rng(3)
    phys = physics_params(FALCON9)
    for _ in range(200):
        r = rng.uniform([-1000, -1000, 0], [1000, 1000, 10000])
        v = rng.uniform(-400, 400, 3)
        w = rng.uniform(-10, 10, 2)
        fast = _compiled.perturbation(r[2], *v, *w, phys)
        np.testing.assert_allclose(fast, perturbation(r, v, w), rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(phys[_compiled.I_GM:_compiled.I_EXPONENT + 1],
                                  [GM, R_EARTH, RHO0, LAPSE / T0, ISA_EXPONENT])


TF = 44.5  # s, planned flight time; then coasting to touchdown (~0.3 s later)
N_PLAN = int(round(TF / DT))
FLIGHT_GUSTS = generate_gusts("any", 7)  # seven switches in the first 45 s


PLAN_RF, PLAN_VF = np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, -0.1])


def plan_zoh(dyn, r_f=PLAN_RF, v_f=PLAN_VF):
    """ZOH thrust ``u_k = lam1 b_k + lam2 dt`` (minimum-energy form) reaching
    ``(r_f, v_f)`` at TF, by Broyden shooting through ``dyn`` from the double
    integrator's exact Jacobian. Only needs to be a realistic thrust history."""
    t_k = np.arange(N_PLAN) * DT
    b = DT * (TF - t_k - 0.5 * DT)
    jac = np.kron(np.array([[b @ b, DT * b.sum()], [DT * b.sum(), N_PLAN * DT * DT]]), np.eye(3))
    up = np.array([0.0, 0.0, 1.0])
    lam = np.linalg.solve(jac, np.concatenate([r_f - R0 - V0 * TF + 0.5 * G0 * TF**2 * up,
                                               v_f - V0 + G0 * TF * up]))
    err_old = step = None
    for _ in range(30):
        u = np.outer(b, lam[:3]) + DT * lam[3:]
        _, r, v, _ = fly(dyn, u, coast=False)
        err = np.concatenate([r - r_f, v - v_f])
        if np.max(np.abs(err)) < 1e-3:
            return u
        if err_old is not None:
            jac += np.outer(err - err_old - jac @ step, step) / (step @ step)
        step = -np.linalg.solve(jac, err)
        lam, err_old = lam + step, err
    raise AssertionError(f"plan did not converge: {err}")


def fly(dyn, u, coast=True):
    """Fly the ZOH thrust ``u`` from (R0, V0), then coast until touchdown (if ``coast``).

    Returns ``(t, r, v, touchdown)`` at the end of the plan or at touchdown.
    """
    t, r, v = 0.0, R0.copy(), V0.copy()
    for k in range(10 * N_PLAN):
        if k == len(u) and not coast:
            break
        law = ThrustLaw(VECTOR, u[k]) if k < len(u) else ThrustLaw(COAST)
        res = dyn.step(k * DT, r, v, DT, law)
        t, r, v = res.t, res.r, res.v
        if res.touchdown:
            return t, r, v, True
    return t, r, v, False


def tight_reference(u, gusts):
    """Independent DOP853 at rtol 1e-13 of the ZOH flight, then coasting to touchdown.

    One integration carried across the whole flight, restarted only where the
    right-hand side jumps (ZOH step boundaries, gust switches); touchdown by the
    event root finder. Returns the state at TF and ``(t, y)`` at touchdown.
    """
    y = np.concatenate([R0, V0])
    def ground(_t, s):
        return s[2]

    ground.terminal, ground.direction = True, -1.0
    at_tf = None
    for k in range(10 * N_PLAN):
        if k == len(u):
            at_tf = y.copy()
        uk = u[k] if k < len(u) else np.zeros(3)
        t0, t1 = k * DT, (k + 1) * DT
        cuts = [t0, *gusts.switches_between(t0, t1).tolist(), t1]
        for a, b in pairwise(cuts):
            w = gusts.at(np.asarray(0.5 * (a + b)))
            sol = solve_ivp(lambda _t, s, w=w, uk=uk: np.concatenate([s[3:],
                                                                      perturbation(s[:3], s[3:], w, FALCON9) + uk]),
                            (a, b), y, method="DOP853", rtol=1e-13, atol=1e-12, events=ground)
            if sol.t_events[0].size:
                return at_tf, float(sol.t_events[0][0]), sol.y_events[0][0]
            y = sol.y[:, -1]
    raise AssertionError("no touchdown")


@pytest.fixture(scope="module")
def flight():
    dyn = Dynamics(gusts=FLIGHT_GUSTS)
    u = plan_zoh(dyn)
    return dyn, u, tight_reference(u, FLIGHT_GUSTS)


def test_whole_flight_matches_tight_reference(flight):
    """44.5 s (2225 steps, 7 gust switches inside steps) against DOP853 at rtol 1e-13."""
    dyn, u, (y_tf, _, _) = flight
    assert np.sum(FLIGHT_GUSTS.switches_between(0.0, TF) % DT > 0) == 7
    t, r, v, touchdown = fly(dyn, u, coast=False)
    assert not touchdown and t == pytest.approx(TF, abs=1e-12)
    # Measured: 1.5e-11 m and 1.3e-11 m/s, the round-off of 2225 steps: substeps of
    # 20, 10 or 2.5 ms give the same 0.4..4e-11 m, the former DOP853 path 3e-12 m.
    assert np.max(np.abs(r - y_tf[:3])) <= 1e-8
    assert np.max(np.abs(v - y_tf[3:])) <= 1e-9


def test_touchdown_matches_event_located_reference(flight):
    dyn, u, (_, t_ref, y_ref) = flight
    t, r, v, touchdown = fly(dyn, u)
    assert touchdown and TF < t < TF + 1.0 and (t / DT) % 1.0 > 1e-3  # inside a step
    # Measured: 3e-12 s, 1e-13 m, 5e-11 m/s (|a| ~ 10 m/s^2 times the time difference).
    assert abs(t - t_ref) <= 1e-9
    assert r[2] == 0.0
    assert np.max(np.abs(r - y_ref[:3])) <= 1e-8
    assert np.max(np.abs(v - y_ref[3:])) <= 1e-8


def test_steps_are_deterministic(flight):
    dyn, u, _ = flight
    first = fly(dyn, u)
    again = fly(Dynamics(gusts=FLIGHT_GUSTS), u)
    assert first[0] == again[0] and first[3] == again[3]
    assert np.array_equal(first[1], again[1]) and np.array_equal(first[2], again[2])


DROP_R0, DROP_V0 = np.array([5.0, -3.0, 12.0]), np.array([4.0, 2.0, -6.0])


def drop(dyn, law, r0=DROP_R0, v0=DROP_V0):
    """Steps from (r0, v0) under ``law`` until touchdown; the last step's result."""
    t, r, v = 0.0, r0, v0
    for _ in range(200):
        res = dyn.step(t, r, v, DT, law)
        t, r, v = res.t, res.r, res.v
        if res.touchdown:
            return res
    raise AssertionError("no touchdown")


@pytest.mark.parametrize("law, limit", [(ThrustLaw(COAST), None), (ThrustLaw(HOLD), 5.0),
                                        (ThrustLaw(VECTOR, [1.0, -0.5, 9.0]), 8.0)])
def test_touchdown_after_a_gust_switch_in_the_step_agrees_between_methods(law, limit):
    """Short drops onto the pad with a switch 4 ms before touchdown (clipped HOLD, VECTOR)."""
    calm = drop(Dynamics(thrust_limit=limit), law)
    switch = calm.t - 0.004
    assert (switch / DT) % 1.0 < 0.8  # the switch is inside the touchdown step
    gusts = GustProfile([switch], [[0.0, 0.0], [-10.0, 10.0]])
    fast, ref = (drop(Dynamics(gusts=gusts, thrust_limit=limit, method=m), law) for m in METHODS)
    assert fast.clipped == ref.clipped == (limit is not None)
    assert fast.t > switch and fast.t != calm.t
    # The DOP853 path runs at rtol 1e-11: it, not RK4, limits this agreement.
    assert abs(fast.t - ref.t) <= 1e-10
    assert np.max(np.abs(fast.r - ref.r)) <= 1e-9 and np.max(np.abs(fast.v - ref.v)) <= 1e-9


def test_hold_with_clipping_matches_dop853():
    """Clipped hold thrust (velocity not held) over 2 s with a gust switch."""
    gusts = GustProfile([0.731], [[2.0, -3.0], [-9.0, 5.0]])
    out = []
    for m in METHODS:
        dyn = Dynamics(gusts=gusts, thrust_limit=4.0, method=m)
        t, r, v = 0.0, R0, V0
        for _ in range(100):
            res = dyn.step(t, r, v, DT, ThrustLaw(HOLD))
            t, r, v = res.t, res.r, res.v
            assert res.clipped
        out.append(np.concatenate([r, v]))
    np.testing.assert_allclose(out[0], out[1], rtol=0, atol=1e-9)


def test_non_finite_state_raises():
    """Above 44.3 km the ISA density is NaN: the step reports it instead of returning NaN.

    (RK4 path only: solve_ivp on a NaN right-hand side does not return in 60 s; the
    plant never gets there, it stops flights above MAX_ALTITUDE.)
    """
    dyn = Dynamics()
    with pytest.raises(FloatingPointError):
        dyn.step(0.0, np.array([0.0, 0.0, 5.0e4]), np.zeros(3), DT, ThrustLaw(COAST))


def test_unknown_method_or_negative_limit_is_refused():
    with pytest.raises(ValueError):
        Dynamics(method="euler")
    with pytest.raises(ValueError):
        Dynamics(thrust_limit=-1.0)
