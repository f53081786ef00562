"""The guidance's state estimator, engine model and bounded plans, against independent computations."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.guidance.closed_loop.bounded import bounded_plan, fixed_time_plan, violation
from mavguide.guidance.closed_loop.engine import EngineModel, EngineSettings, lag_mean_weight, lead_command
from mavguide.guidance.closed_loop.estimator import EstimatorSettings, StateEstimator, walk_noise
from mavguide.guidance.closed_loop.law import ClosedLoopGuidance, GuidanceSettings
from mavguide.guidance.planning.algorithm1 import plan_landing
from mavguide.model.physics import Environment
from mavguide.model.thrust import bound_command
from mavguide.model.vehicle import Vehicle

RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def _vacuum() -> Environment:
    """No drag (zero areas): the model is the inverse-square gravity alone, nearly linear."""
    return Environment(vehicle=Vehicle(mass=1.0, cd=0.0, area_x=0.0, area_y=0.0, area_z=0.0))


# ---------------------------------------------------------------------- the filter
def test_walk_noise_matches_integrated_covariance():
    """Q is the covariance of (r, v, d) after h of a white d' (here by quadrature of Phi(s) G G^T Phi(s)^T)."""
    h, q = 0.3, 0.7
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    s = np.linspace(0.0, h, 4001)
    integrand = []
    for si in s:
        Phi = np.eye(3) + A * si + A @ A * si**2 / 2
        g = Phi @ np.array([0.0, 0.0, 1.0])
        integrand.append(q * np.outer(g, g))
    expected = np.trapezoid(np.array(integrand), s, axis=0)
    Q = walk_noise(h, q)
    np.testing.assert_allclose(Q[np.ix_([0, 3, 6], [0, 3, 6])], expected, rtol=1e-6)


def test_filter_covariance_matches_its_monte_carlo_error():
    """On a model the filter describes exactly (random-walk disturbance, white noise, known
    thrust), the sample covariance of its error over many runs is the filter's own P."""
    env = _vacuum()
    settings = EstimatorSettings(sigma_r=0.3, sigma_v=0.1, disturbance_walk=0.2, initial_sigma_d=0.3)
    runs, steps, dt = 300, 150, 0.02
    rng = np.random.default_rng(7)
    thrust = np.array([0.3, -0.2, 9.8])
    noise = np.repeat([settings.sigma_r, settings.sigma_v], 3)
    # The truths of all runs at once, then their measurements; the filters run one by one.
    r = np.array([0.0, 0.0, 1000.0]) + rng.normal(0.0, settings.sigma_r, (runs, 3))
    v = np.array([1.0, 0.0, -5.0]) + rng.normal(0.0, settings.sigma_v, (runs, 3))
    d = rng.normal(0.0, settings.initial_sigma_d, (runs, 3))
    truth = [np.hstack([r, v, d])]
    for k in range(1, steps + 1):
        truth.append(_true_step(env, truth[-1], (k - 1) * dt, dt, thrust, settings.disturbance_walk, rng))
    z = np.array(truth)[:, :, :6] + rng.normal(0.0, 1.0, (steps + 1, runs, 6)) * noise
    errors, P = [], None
    for j in range(runs):
        est = StateEstimator(settings, env)
        est.start(0.0, z[0, j, :3], z[0, j, 3:])
        est.x[:6] = z[0, j]  # start() takes the measurement: its error is the measurement's noise
        for k in range(1, steps + 1):
            est.predict(k * dt, lambda t0, t1: thrust)
            est.update(z[k, j, :3], z[k, j, 3:])
        errors.append(est.x[:9] - truth[-1][j])
        P = est.P[:9, :9]
    errors = np.array(errors)
    sample = np.cov(errors.T)
    sd = np.sqrt(np.diag(P))
    # each variance within 4 standard errors of its sampling distribution (chi-square, n - 1 dof)
    ratio = np.diag(sample) / sd**2
    assert np.all(np.abs(ratio - 1.0) < 4.0 * math.sqrt(2.0 / (runs - 1))), ratio
    assert np.all(np.abs(errors.mean(axis=0)) < 4.0 * sd / math.sqrt(runs))


def _true_step(env, x, t, h, thrust, walk, rng, pieces=20):
    """The truths ``x`` (one row per run) after ``h``: the model's dynamics integrated finely, d a
    Brownian walk of density walk^2."""
    dt = h / pieces
    n = len(x)
    for i in range(pieces):
        r, v, d = x[:, :3], x[:, 3:6], x[:, 6:9]
        f = env.accel(np.full(n, t + i * dt), r, v)
        dd = rng.normal(0.0, walk * math.sqrt(dt), (n, 3))
        # exact for d linear over the piece: r gets the double integral, v the single
        acc = f + thrust + d
        r = r + v * dt + 0.5 * acc * dt**2 + dd * dt**2 / 6.0
        v = v + acc * dt + dd * dt / 2.0
        x = np.hstack([r, v, d + dd])
    return x


def test_filter_prediction_follows_the_model_like_a_tight_integrator():
    env = Environment()
    est = StateEstimator(EstimatorSettings(), env)
    r0, v0 = np.array([100.0, -50.0, 3000.0]), np.array([10.0, 5.0, -150.0])
    est.start(0.0, r0, v0)
    thrust = np.array([0.5, 0.2, 14.0])
    r, v = est.predicted(0.5, lambda t0, t1: thrust)

    def rhs(t, y):
        return np.concatenate([y[3:], env.accel(np.array([t]), y[None, :3], y[None, 3:])[0] + thrust])

    ref = solve_ivp(rhs, (0.0, 0.5), np.concatenate([r0, v0]), method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(r, ref[:3], atol=1e-6)
    np.testing.assert_allclose(v, ref[3:], atol=1e-6)


def test_filter_refuses_an_outlier_source_and_restarts_when_every_source_disagrees():
    settings = EstimatorSettings(sigma_r=0.1, sigma_v=0.05, max_refused=3)
    est = StateEstimator(settings, _vacuum())
    est.start(0.0, [0.0, 0.0, 100.0], [0.0, 0.0, 0.0])
    assert est.update([50.0, 0.0, 100.0], [0.0, 0.0, 0.0])  # the altitude and the velocity are taken
    assert est.status == {"position": "refused", "altitude": "ok", "velocity": "ok"}
    assert est.x[0] == pytest.approx(0.0)
    for _ in range(3):  # the vehicle is elsewhere by every account: the third such frame restarts on it
        assert not est.update([50.0, 0.0, 300.0], [20.0, 0.0, 0.0])
    assert est.x[0] == pytest.approx(50.0) and est.x[3] == pytest.approx(20.0)
    assert est.refused == {"position": 4, "altitude": 3, "velocity": 3}


@pytest.mark.parametrize(("field", "value", "match"), [
    ("sigma_r", 0.0, "sigma_r must be a positive"),
    ("sigma_v", float("nan"), "sigma_v must be a positive"),
    ("delay", -0.1, "delay must be a finite number >= 0"),
    ("max_refused", 0, "max_refused must be at least 1"),
])
def test_estimator_settings_reject_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        EstimatorSettings(**{field: value})


# ---------------------------------------------------------------------- the engine model
def test_engine_model_mean_is_the_integral_of_the_lag_output():
    """Mean output over an interval spanning several commands, against quadrature of tau a' = c - a."""
    tau = 0.08
    model = EngineModel(EngineSettings(lag=tau))
    commands = [(0.0, [0.0, 0.0, 10.0]), (0.05, [1.0, 0.0, 14.0]), (0.13, [0.0, -1.0, 6.0])]
    for start, c in commands:
        model.enter(start, c)

    def c_at(t):
        return np.array(next(c for start, c in reversed(commands) if start <= t), dtype=float)

    sol = solve_ivp(lambda t, a: (c_at(t) - a) / tau, (0.0, 0.3), [0.0, 0.0, 10.0], max_step=1e-4,
                    rtol=1e-11, atol=1e-12, dense_output=True)
    s = np.linspace(0.02, 0.27, 20001)
    expected = np.trapezoid(sol.sol(s), s, axis=1) / (0.27 - 0.02)
    np.testing.assert_allclose(model.mean(0.02, 0.27), expected, atol=1e-6)
    np.testing.assert_allclose(model.output(0.2), sol.sol(0.2), atol=1e-8)


def _array_mean(history, tau, t0, t1):
    """The lag's mean output over [t0, t1] from ``(start, c, a)`` pieces, on numpy arrays."""
    def segment(t):
        return next((i for i in range(len(history) - 1, -1, -1) if history[i][0] <= t), 0)

    total, i, t = np.zeros(3), segment(t0), t0
    while t < t1:
        end = history[i + 1][0] if i + 1 < len(history) else math.inf
        piece_end = min(end, t1)
        if piece_end > t:
            start, c, a = (history[i][0], np.array(history[i][1]), np.array(history[i][2]))
            e0, e1 = math.exp(-max(t - start, 0.0) / tau), math.exp(-max(piece_end - start, 0.0) / tau)
            total += c * (piece_end - t) + (a - c) * tau * (e0 - e1)
        t, i = piece_end, i + 1
    return total / (t1 - t0)


def test_engine_model_on_floats_is_the_array_arithmetic_to_the_last_bit():
    """The model keeps plain floats for speed; its means and outputs are those of the same
    formulas on numpy arrays, bit for bit, over random histories and intervals."""
    rng = np.random.default_rng(7)
    tau = 0.1
    model = EngineModel(EngineSettings(lag=tau))
    t = 0.0
    for _ in range(300):
        t += float(rng.uniform(0.0, 0.04))
        model.enter(t, rng.normal(0.0, 10.0, 3))
    history = list(model.history)
    for start, _, a in history[1:]:  # each output at a command's start, on arrays
        s0, c0, a0 = history[max(i for i, h in enumerate(history) if h[0] < start)]
        expected = np.array(c0) + (np.array(a0) - np.array(c0)) * math.exp(-(start - s0) / tau)
        assert np.array_equal(np.array(a), expected)
    for _ in range(500):
        t0 = float(rng.uniform(0.0, t))
        t1 = t0 + float(rng.uniform(0.001, 0.1))
        assert np.array_equal(model.mean(t0, t1), _array_mean(history, tau, t0, t1))


def test_engine_model_clips_like_the_plant():
    settings = EngineSettings(thrust_max=20.0, tilt_max_deg=20.0)
    model = EngineModel(settings)
    c = model.enter(0.0, [10.0, 0.0, 30.0])
    np.testing.assert_array_equal(c, bound_command([10.0, 0.0, 30.0], 0.0, 20.0, 20.0)[0])
    assert model.clipped == 1 and np.linalg.norm(c) == pytest.approx(20.0)


def test_lead_command_makes_the_mean_over_the_lag_time_what_was_asked():
    tau, h = 0.1, 0.02
    a_start, u = np.array([0.0, 0.0, 18.0]), np.array([0.3, 0.0, 9.8])
    c = lead_command(u, a_start, tau, h)
    model = EngineModel(EngineSettings(lag=tau))
    model.history.append((0.0, a_start, a_start))  # the lag's output at 0 is a_start
    model.enter(0.0, c)
    np.testing.assert_allclose(model.mean(0.0, tau), u, atol=1e-12)
    assert lag_mean_weight(tau, tau) == pytest.approx(1.0 - math.exp(-1.0))


# ---------------------------------------------------------------------- bounded plans
def _case(k: int):
    rng = np.random.default_rng([1, k])
    return rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000]), rng.uniform([-100, -100, -500], [100, 100, -300])


def test_fixed_time_plan_at_the_optimal_time_is_the_optimal_plan():
    env = Environment()
    r0, v0 = _case(0)
    optimal = plan_landing(r0, v0, RF, VF, env)
    fixed = fixed_time_plan(optimal.T, optimal, RF, VF, env)
    scale = np.linalg.norm(optimal.a0)
    assert np.linalg.norm(fixed.a0 - optimal.a0) / scale < 1e-7
    assert np.linalg.norm(fixed.a1 - optimal.a1) * optimal.T / scale < 1e-7


def test_fixed_time_plan_lands_under_the_true_dynamics():
    """A plan made for another final time still meets the target when flown through a tight integrator."""
    env = Environment()
    r0, v0 = _case(3)
    optimal = plan_landing(r0, v0, RF, VF, env)
    plan = fixed_time_plan(optimal.T * 1.2, optimal, RF, VF, env)

    def rhs(t, y):
        return np.concatenate([y[3:], env.accel(np.array([t]), y[None, :3], y[None, 3:])[0] + plan.control(t)])

    end = solve_ivp(rhs, (0.0, plan.T), np.concatenate([r0, v0]), method="DOP853", rtol=1e-11, atol=1e-9).y[:, -1]
    assert np.linalg.norm(end[:3] - RF) < 1e-2 and np.linalg.norm(end[3:] - VF) < 1e-3
    assert plan.cost > optimal.cost  # the optimum is the optimum


@pytest.mark.parametrize("k", range(4))
def test_bounded_plan_stays_inside_the_bounds_or_says_it_cannot(k):
    env = Environment()
    r0, v0 = _case(k)
    optimal = plan_landing(r0, v0, RF, VF, env)
    u = np.linalg.norm(optimal.control(np.array([0.0, optimal.T])), axis=1)
    peak = float(u.max())
    for thrust_max in (peak * 1.01, peak * 0.99, peak * 0.7):
        engine = EngineSettings(thrust_max=thrust_max)
        result = bounded_plan(optimal, RF, VF, env, engine)
        assert result.feasible == (violation(result.plan, engine) == 0.0)
        if thrust_max > peak:
            assert result.plan is optimal and result.feasible
        elif result.feasible:  # another final time stays inside
            # (not always at a higher energy: Algorithm 1's T solves the linear problem's free-time
            # condition with the forcing frozen, and a slightly shorter flight can cost ~0.1 % less)
            assert result.plan.T != optimal.T and result.plan.cost < 1.01 * optimal.cost
        else:
            assert 0.0 < result.excess <= violation(optimal, engine)
    # a percent over at the start (cases 1 and 2 brake hardest first): a shorter flight is inside
    engine = EngineSettings(thrust_max=peak * 0.99)
    if u[0] > 1.1 * u[1]:
        result = bounded_plan(optimal, RF, VF, env, engine)
        assert result.feasible and result.plan.T < optimal.T
    # far over: no linear control can, and the least excess is what is reported
    assert not bounded_plan(optimal, RF, VF, env, EngineSettings(thrust_max=peak * 0.7)).feasible


def test_guidance_reports_infeasible_plans():
    settings = GuidanceSettings(engine=EngineSettings(thrust_max=12.0))
    guidance = ClosedLoopGuidance(settings, Environment())
    r0, v0 = _case(1)
    guidance.update(0.0, r0, v0)
    assert guidance.infeasible is not None and guidance.infeasible > 0.0
    summary = guidance.stats.summary()
    assert summary["infeasible"] is True and summary["infeasible_plans"] == 1


# ---------------------------------------------------------------------- the filter's compiled steps
def _states(rng, n):
    """States of a landing: 0-30 km up, up to 400 m/s, gusts to 20 m/s; the first at rest in still air."""
    r = rng.uniform([-500.0, -500.0, 0.0], [500.0, 500.0, 3.0e4], (n, 3))
    v = rng.uniform(-400.0, 400.0, (n, 3))
    w = rng.uniform(-20.0, 20.0, (n, 2))
    v[0], w[0] = 0.0, 0.0
    return r, v, w


@pytest.mark.parametrize("wind_model", ["push", "airspeed"])
def test_the_compiled_jacobians_equal_the_numpy_ones_and_the_finite_differences(wind_model):
    from mavguide.model import perturbation as pert
    from mavguide.model.physics import perturbation, perturbation_jacobians, physics_params

    r, v, w = _states(np.random.default_rng(7), 12)
    phys = physics_params(wind_model=wind_model)
    dfdr_np, dfdv_np = perturbation_jacobians(r, v, w, wind_model=wind_model)
    for k in range(len(r)):
        dfdr, dfdv = pert.jacobians(r[k, 2], *v[k], *w[k], phys)
        np.testing.assert_allclose(dfdr, dfdr_np[k], rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(dfdv, dfdv_np[k], rtol=1e-12, atol=1e-300)
        for j, (step_r, step_v) in enumerate(zip(np.eye(3) * 1e-3, np.eye(3) * 1e-4, strict=True)):
            diff_r = (perturbation(r[k] + step_r, v[k], w[k], wind_model=wind_model)
                      - perturbation(r[k] - step_r, v[k], w[k], wind_model=wind_model)) / 2e-3
            np.testing.assert_allclose(dfdr[:, j], diff_r, rtol=1e-5, atol=1e-12)
            if k > 0:  # |u| = 0 at the first: f is not differentiable by differences there, only O(|u|^2)
                diff_v = (perturbation(r[k], v[k] + step_v, w[k], wind_model=wind_model)
                          - perturbation(r[k], v[k] - step_v, w[k], wind_model=wind_model)) / 2e-4
                np.testing.assert_allclose(dfdv[:, j], diff_v, rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("wind_model", ["push", "airspeed"])
def test_the_compiled_filter_steps_equal_their_numpy_forms(wind_model):
    """Heun's mean step and Phi P Phi^T + Q, written again here with numpy, on random states."""
    from mavguide.guidance.closed_loop import filter_steps
    from mavguide.model.physics import perturbation, perturbation_jacobians, physics_params

    rng = np.random.default_rng(11)
    r, v, w = _states(rng, 6)
    phys = physics_params(wind_model=wind_model)
    h, q, q_scale = 0.02, 0.3, 0.01
    for k in range(len(r)):
        x = np.concatenate([r[k], v[k], rng.normal(0.0, 0.5, 3), [rng.normal(0.0, 0.05)]])
        a, w1 = rng.normal(0.0, 10.0, 3), w[k] + rng.normal(0.0, 1.0, 2)
        push = (1.0 + x[9]) * a + x[6:9]
        acc0 = perturbation(x[:3], x[3:6], w[k], wind_model=wind_model) + push
        r1, v1 = x[:3] + h * x[3:6] + 0.5 * h * h * acc0, x[3:6] + h * acc0
        acc1 = perturbation(r1, v1, w1, wind_model=wind_model) + push
        expected = np.concatenate([x[:3] + h * x[3:6] + h * h * (acc0 / 3 + acc1 / 6),
                                   x[3:6] + 0.5 * h * (acc0 + acc1), x[6:]])
        np.testing.assert_allclose(filter_steps.mean_step(x, h, a, w[k], w1, phys), expected, rtol=1e-13, atol=1e-9)

        G = rng.normal(size=(10, 10))
        P = G @ G.T
        dfdr, dfdv = perturbation_jacobians(x[:3], x[3:6], w[k], wind_model=wind_model)
        A = np.zeros((10, 10))
        A[0:3, 3:6], A[3:6, 0:3], A[3:6, 3:6], A[3:6, 6:9], A[3:6, 9] = np.eye(3), dfdr[0], dfdv[0], np.eye(3), a
        Phi = np.eye(10) + A * h + (A * h) @ (A * h) / 2 + (A * h) @ (A * h) @ (A * h) / 6
        expected_P = Phi @ P @ Phi.T + walk_noise(h, q, q_scale)
        got = filter_steps.covariance_step(x, P, h, a, w[k], walk_noise(h, q, q_scale), phys)
        np.testing.assert_allclose(got, expected_P, rtol=1e-12, atol=1e-12)


def test_the_compiled_update_equals_its_numpy_form():
    """The update by each source's parts: innovation, its normalised square and the Joseph form, in numpy."""
    from mavguide.guidance.closed_loop import filter_steps

    rng = np.random.default_rng(5)
    for parts in ([0, 1], [2], [3, 4, 5]):
        G = rng.normal(size=(10, 10))
        P, x = G @ G.T + np.eye(10), rng.normal(size=10)
        z, noise = x[parts] + rng.normal(size=len(parts)), 0.7
        H = np.eye(10)[parts]
        R = noise * np.eye(len(parts))
        S = H @ P @ H.T + R
        innovation = z - H @ x
        K = P @ H.T @ np.linalg.inv(S)
        IKH = np.eye(10) - K @ H
        nis, x_new, P_new = filter_steps.update_step(x, P, np.array(parts), z, noise)
        assert nis == pytest.approx(innovation @ np.linalg.inv(S) @ innovation, rel=1e-12)
        np.testing.assert_allclose(x_new, x + K @ innovation, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(P_new, IKH @ P @ IKH.T + K @ R @ K.T, rtol=1e-10, atol=1e-12)
