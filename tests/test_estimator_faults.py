"""The state estimator under sensor faults: a source missing (NaN) or stuck coasts on the model."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.guidance.closed_loop.estimator import EstimatorSettings, StateEstimator
from mavguide.model.physics import Environment
from mavguide.model.vehicle import Vehicle

RATE = 50.0
THRUST = np.array([0.3, -0.2, 8.0])  # m/s^2: a descent that brakes less than gravity
BRAKING = np.array([0.3, -0.2, 16.0])  # m/s^2: one that brakes harder


def _vacuum() -> Environment:
    return Environment(vehicle=Vehicle(mass=1.0, cd=0.0, area_x=0.0, area_y=0.0, area_z=0.0))


def _truth(env: Environment, seconds: float) -> np.ndarray:
    """(t, r, v) rows of a descent from 1 km at 60 m/s under the constant thrust."""
    def rhs(t, y):
        return np.concatenate([y[3:], env.accel(np.array([t]), y[None, :3], y[None, 3:])[0] + THRUST])

    times = np.arange(0.0, seconds, 1.0 / RATE)
    y0 = np.array([20.0, -10.0, 1000.0, 3.0, 1.0, -60.0])
    sol = solve_ivp(rhs, (0.0, seconds), y0, t_eval=times, rtol=1e-10, atol=1e-9)
    return np.column_stack([times, sol.y.T])


def _fly(measure, seconds: float = 12.0, seed: int = 1):
    """Feed the filter noisy measurements of the truth, ``measure(t, z)`` faulting them; returns the
    filter, its worst position and velocity errors and the largest east position variance."""
    env, settings = _vacuum(), EstimatorSettings(sigma_r=0.1, sigma_v=0.05)
    rng = np.random.default_rng(seed)
    est = StateEstimator(settings, env)
    worst_r = worst_v = widest = 0.0
    for row in _truth(env, seconds):
        t, truth = row[0], row[1:]
        z = measure(t, truth + rng.normal(0.0, np.repeat([0.1, 0.05], 3)))
        if not est.ready:
            est.start(t, z[:3], z[3:])
            continue
        est.predict(t, lambda t0, t1: THRUST)
        est.update(z[:3], z[3:])
        assert est.x is not None
        worst_r = max(worst_r, _error(est.x[:3], truth[:3]))
        worst_v = max(worst_v, _error(est.x[3:6], truth[3:]))
        widest = max(widest, float(est.P[0, 0]))
    return est, worst_r, worst_v, widest


def _error(estimate, truth) -> float:
    error = float(np.linalg.norm(estimate - truth))
    return error if np.isfinite(error) else np.inf


def test_gps_off_coasts_the_horizontal_part_and_takes_it_back():
    """GPS off for 5 s (position and velocity NaN, the altitude still measured): the altitude
    is used, the rest coasts with its covariance widened, and the GPS is taken when back."""
    def gps_off(t, z):
        if 3.0 <= t < 8.0:
            z = z.copy()
            z[[0, 1, 3, 4, 5]] = np.nan
        return z

    est, worst_r, worst_v, widest = _fly(gps_off)
    assert np.all(np.isfinite(est.x)) and worst_r < 3.0 and worst_v < 0.5
    assert widest > 100 * 0.1**2  # coasting, the horizontal covariance grew (and the gate with it)
    assert est.missing == {"position": 250, "altitude": 0, "velocity": 250}
    assert est.status == {"position": "ok", "altitude": "ok", "velocity": "ok"}
    assert sum(est.refused.values()) <= 2  # the gate's 1e-6 tail, and a little for the coast


def test_a_stuck_altitude_is_refused_and_the_filter_coasts_on_the_velocity():
    """Baro stuck from t = 2 s while the vehicle descends at 60 m/s: the altitude's innovation
    grows, so it stays refused, and the altitude follows the measured velocity."""
    held = {}

    def baro_stuck(t, z):
        if t >= 2.0:
            z = z.copy()
            z[2] = held.setdefault("z", z[2])
        return z

    est, worst_r, worst_v, _ = _fly(baro_stuck)
    assert worst_r < 1.0 and worst_v < 0.5
    assert est.status["altitude"] == "refused" and est.refused_in_row["altitude"] > 400
    assert est.refused["position"] + est.refused["velocity"] <= 2


def test_a_biased_position_is_refused_until_the_coast_covers_it():
    """GPS 30 m off to the east from t = 2 s: refused at once (the estimate stays on the truth)."""
    def gps_wrong(t, z):
        if t >= 2.0:
            z = z.copy()
            z[0] += 30.0
        return z

    est, worst_r, _, _ = _fly(gps_wrong, seconds=6.0)
    assert worst_r < 1.0 and est.status["position"] == "refused"


@pytest.mark.parametrize("df", [1, 2, 3])
@pytest.mark.parametrize("tail", [0.5, 1e-3, 1e-6, 1e-9])
def test_the_gates_closed_form_chi_square_agrees_with_scipy(df, tail):
    from scipy.stats import chi2

    from mavguide.guidance.closed_loop.estimator import chi2_isf, chi2_survival

    assert chi2_isf(tail, df) == pytest.approx(chi2.isf(tail, df), rel=1e-9)
    for x in (0.1, 1.0, 7.5, 30.0):
        assert chi2_survival(x, df) == pytest.approx(chi2.sf(x, df), rel=1e-9)


def test_the_engine_off_is_followed_not_refused_as_two_faulty_sensors():
    """The engine off for 2 s from t = 3 s while the filter is told the thrust goes on: the
    altitude (baro) and the velocity (GPS) leave the model together. Two independent sensors
    that agree against the model say the vehicle changed: the filter restarts from them and
    follows the fall instead of coasting on the thrust it was told of."""
    env, settings = _vacuum(), EstimatorSettings(sigma_r=0.1, sigma_v=0.05)

    def thrust(t):
        return np.zeros(3) if 3.0 <= t < 5.0 else THRUST

    def rhs(t, y):
        return np.concatenate([y[3:], env.accel(np.array([t]), y[None, :3], y[None, 3:])[0] + thrust(t)])

    times = np.arange(0.0, 9.0, 1.0 / RATE)
    y0 = np.array([20.0, -10.0, 1000.0, 3.0, 1.0, -60.0])
    truth = solve_ivp(rhs, (0.0, 9.0), y0, t_eval=times, rtol=1e-10, atol=1e-9, max_step=0.01).y.T
    rng = np.random.default_rng(3)
    est = StateEstimator(settings, env)
    late_r = late_v = 0.0
    for t, row in zip(times, truth, strict=True):
        z = row + rng.normal(0.0, np.repeat([0.1, 0.05], 3))
        if not est.ready:
            est.start(t, z[:3], z[3:])
            continue
        est.predict(t, lambda t0, t1: THRUST)  # the command, not the engine's
        est.update(z[:3], z[3:])
        if t >= 6.0:
            late_r = max(late_r, _error(est.x[:3], row[:3]))
            late_v = max(late_v, _error(est.x[3:6], row[3:]))
    assert late_r < 1.0 and late_v < 0.5
    assert est.status == {"position": "ok", "altitude": "ok", "velocity": "ok"}


def _fly_short_of_thrust(commanded: np.ndarray, delivered: float, seconds: float, seed: int, after: float):
    """The engine delivers ``delivered`` times the command from t = 2 s, the filter told the full
    command; returns the filter, and its gains, disturbance sizes and velocity errors from ``after`` on.
    The scale stays shut (gain 1) on the healthy engine before."""
    env, settings = _vacuum(), EstimatorSettings(sigma_r=0.1, sigma_v=0.05)

    def thrust(t):
        return delivered * commanded if t >= 2.0 else commanded

    def rhs(t, y):
        return np.concatenate([y[3:], env.accel(np.array([t]), y[None, :3], y[None, 3:])[0] + thrust(t)])

    times = np.arange(0.0, seconds, 1.0 / RATE)
    y0 = np.array([20.0, -10.0, 1000.0, 3.0, 1.0, -60.0])
    truth = solve_ivp(rhs, (0.0, seconds), y0, t_eval=times, rtol=1e-10, atol=1e-9, max_step=0.01).y.T
    rng = np.random.default_rng(seed)
    est = StateEstimator(settings, env)
    late = []
    for t, row in zip(times, truth, strict=True):
        z = row + rng.normal(0.0, np.repeat([0.1, 0.05], 3))
        if not est.ready:
            est.start(t, z[:3], z[3:])
            continue
        est.predict(t, lambda t0, t1: commanded)
        est.update(z[:3], z[3:])
        if t < 2.0:
            assert est.thrust_gain == 1.0
        if t >= after:
            late.append((est.thrust_gain, float(np.linalg.norm(est.disturbance)), _error(est.x[3:6], row[3:])))
    gains, disturbances, velocity_errors = (np.array(column) for column in zip(*late, strict=True))
    return est, gains, disturbances, velocity_errors


def test_a_thrust_shortfall_opens_the_scale_state_and_its_gain_converges():
    """The engine delivers 70 % of a braking thrust from t = 2 s: 4.8 m/s^2 missing, beyond the
    disturbance's bound (2 m/s^2). The altitude and the velocity leave the model together, the
    restart opens the scale state, and the gain converges to the engine's within 2 s."""
    est, gains, _, velocity_errors = _fly_short_of_thrust(BRAKING, 0.7, 8.0, seed=4, after=4.0)
    assert est.scale_open and est.restarts >= 1
    assert np.max(np.abs(gains - 0.7)) < 0.03
    assert np.max(velocity_errors) < 0.2


def test_a_shortfall_the_bounded_disturbance_cannot_take_opens_the_scale_state():
    """The engine delivers 60 % of a thrust of 8 m/s^2 from t = 2 s: 3.2 m/s^2 missing, beyond the
    disturbance's bound (2 m/s^2) but small enough that the filter's corrections keep every source
    inside its gate (no restart). The disturbance held at its bound opens the scale state, and
    the gain converges to the engine's."""
    est, gains, disturbances, _ = _fly_short_of_thrust(THRUST, 0.6, 10.0, seed=5, after=7.0)
    assert est.scale_open and est.restarts == 0
    assert np.max(np.abs(gains - 0.6)) < 0.03
    assert np.max(disturbances) < 0.5 * est.settings.max_disturbance  # the scale took the shortfall, not d
