"""Vehicle profiles, in process: the sensors' statistics and delay, the engine's bounds, lag and
delay against closed forms and an independent integration, determinism, the ideal default.

The vehicle is a real :class:`PlantVehicle` fed real pymavlink messages; only the
sockets are left out (the MAVLink stream is tested in test_plant_imperfect_flight.py).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.vocabulary import FRAME_LOCAL_NED, TYPE_MASK_ACCEL
from mavguide.model.frames import setpoint_ned_to_thrust_enu
from mavguide.model.physics import perturbation
from mavguide.model.vehicle import FALCON9
from plant_sim.actuator import Actuator, bound_command, lag_moments, misalignment_matrix
from plant_sim.config import PlantConfig
from plant_sim.profile import IDEAL, PRESETS, ProfileError, VehicleProfile, profile_from_dict
from plant_sim.routing import Origin
from plant_sim.vehicle import PlantVehicle

pytestmark = pytest.mark.timeout(120)

ORIGIN = Origin("offboard", ("127.0.0.1", 9), (255, 190))
RATE, DT = 50.0, 0.02


def _setpoint(ms: int, a_ned):
    return mavlink.MAVLink_set_position_target_local_ned_message(
        ms, 1, 1, FRAME_LOCAL_NED, TYPE_MASK_ACCEL, 0, 0, 0, 0, 0, 0, *map(float, a_ned), 0, 0)


def _command(command: int, *params: float):
    p = [*params, *[0.0] * (7 - len(params))]
    return mavlink.MAVLink_command_long_message(1, 1, command, 0, *p)


def fly(profile: VehicleProfile, command, steps: int, seed: int = 3, **config):
    """Lockstep flight of ``steps`` steps answering step ``j`` with ``command(j)`` (NED a_sp).

    Returns the vehicle and, per frame from the scenario start, the true state, the
    reported state, the ``sp_ms`` of the step that ended there and the frame's stamp.
    The vehicle's STATUSTEXTs are left in ``vehicle.texts``.
    """
    v = PlantVehicle(PlantConfig(lockstep=True, profile=profile, seed=seed, **config))
    wall = 0.0
    v.start(wall)
    for _ in range(3):
        v.handle(_setpoint(v.grid.ms(v.k), command(0)), ORIGIN, wall)
    v.handle(_command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6), ORIGIN, wall)
    v.handle(_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), ORIGIN, wall)
    frames = [(np.concatenate([v.r, v.v]), np.concatenate(v.reported_state()), None, v.grid.ms(v.k))]
    v.texts = []
    for j in range(steps):
        wall += 1e-4  # well inside the loss timeout (wall time in lockstep)
        v.handle(_setpoint(v.grid.ms(v.k), command(j)), ORIGIN, wall)
        v.texts += [o.msg.text for o in v.drain() if o.msg.get_type() == "STATUSTEXT"]
        if v.actuator is not None:
            v.engine_outputs = [*getattr(v, "engine_outputs", []), v.actuator.output]
        frames.append((np.concatenate([v.r, v.v]), np.concatenate(v.reported_state()), v.held_ms, v.grid.ms(v.k)))
        if v.over:
            break
    return v, frames


def steady(j):
    return (0.0, 0.0, -10.0)  # 19.8 m/s^2 up: a slowing descent from 9 km that stays airborne for a minute


# ----------------------------------------------------------------------------- profiles
def test_presets_hold_the_issues_values_and_ideal_is_the_default():
    assert PlantConfig().profile == IDEAL == PRESETS["ideal"] == VehicleProfile()
    r, h = PRESETS["realistic"], PRESETS["harsh"]
    assert (r.sigma_r, r.sigma_v, r.sensor_delay_ms, r.thrust_lag_ms) == (0.1, 0.05, 20.0, 50.0)
    assert (r.thrust_scale, r.mass_factor, r.cd_factor) == (1.02, 1.03, 1.10)
    assert (h.sigma_r, h.sigma_v, h.sensor_delay_ms, h.thrust_lag_ms) == (0.5, 0.2, 50.0, 100.0)
    assert h.misalignment_deg == 0.5
    assert (h.thrust_scale, h.mass_factor, h.cd_factor) == (1.05, 1.05, 1.20) and h.thrust_max > 0


@pytest.mark.parametrize("data, why", [
    ({"sigma_r": -0.1}, "sigma_r must be in"),
    ({"thrust_min": 12.0, "thrust_max": 10.0}, "thrust_min 12 is above thrust_max 10"),
    ({"sigma": 1.0}, "unknown profile field(s): sigma"),
    ({"sigma_r": "0.1"}, "must be a number"),
    ({"sigma_r": True}, "must be a number"),
    ({"sigma_r": float("nan")}, "must be finite"),
    ({"thrust_scale": 0.0}, "thrust_scale must be in (0"),
    ({"thrust_lag_ms": 0.5}, "thrust_lag_ms must be 0 (off) or >= 1 ms"),
    ([0.1], "a JSON object"),
])
def test_bad_profiles_are_refused_with_the_reason(data, why):
    with pytest.raises(ProfileError, match=None) as info:
        profile_from_dict(data)
    assert why in str(info.value)


def test_a_profile_overrides_its_base_field_by_field():
    p = profile_from_dict({"sigma_r": 0.3}, PRESETS["realistic"])
    assert p.sigma_r == 0.3 and p.thrust_lag_ms == 50.0
    assert p.true_vehicle(FALCON9).cd == pytest.approx(FALCON9.cd * 1.1)
    assert IDEAL.true_vehicle(FALCON9) is FALCON9


# ----------------------------------------------------------------------------- the ideal default
def test_the_ideal_vehicle_has_no_engine_nor_sensor_model_and_flies_the_old_path():
    v, frames = fly(IDEAL, steady, 100)
    assert v.actuator is None and v.sensors is None and v.dyn.vehicle is FALCON9
    assert all(np.array_equal(true, seen) for true, seen, *_ in frames)
    # sp_ms is the setpoint echoing the frame the step started from, as before.
    assert all(sp == ms - 20 for _, _, sp, ms in frames[1:])
    assert v.event is None and v.saturated_steps == 0


def test_profile_flights_are_deterministic_and_the_seed_matters():
    a = fly(PRESETS["harsh"], steady, 300)[1]
    b = fly(PRESETS["harsh"], steady, 300)[1]
    c = fly(PRESETS["harsh"], steady, 300, vehicle_seed=99)[1]
    assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(a, b, strict=True))
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(a, c, strict=True))  # the truth is not noisy
    assert not np.array_equal(a[-1][1], c[-1][1])


# ----------------------------------------------------------------------------- sensors
def test_sensor_noise_has_the_configured_mean_and_variance():
    sigma_r, sigma_v, n = 0.5, 0.2, 3000
    _, frames = fly(VehicleProfile(sigma_r=sigma_r, sigma_v=sigma_v), steady, n)
    err = np.array([seen - true for true, seen, *_ in frames])
    assert err.shape == (n + 1, 6)
    for axis in range(6):
        sigma = sigma_r if axis < 3 else sigma_v
        e = err[:, axis]
        # Sample mean within 4 standard errors; sample variance within 4 of its standard errors.
        assert abs(e.mean()) < 4 * sigma / math.sqrt(e.size)
        assert abs(e.var(ddof=1) - sigma**2) < 4 * sigma**2 * math.sqrt(2.0 / (e.size - 1))
        # White: the lag-one correlation is within 4 / sqrt(n) of zero.
        assert abs(np.corrcoef(e[1:], e[:-1])[0, 1]) < 4 / math.sqrt(e.size)
    corr = np.corrcoef(err.T)  # independent axes
    assert np.all(np.abs(corr[~np.eye(6, dtype=bool)]) < 4 / math.sqrt(err.shape[0]))


def test_sensor_bias_is_a_random_walk_from_zero():
    q_r, q_v, n = 0.3, 0.05, 3000
    _, frames = fly(VehicleProfile(bias_walk_r=q_r, bias_walk_v=q_v), steady, n)
    bias = np.array([seen - true for true, seen, *_ in frames])
    assert np.array_equal(bias[0], np.zeros(6))  # b_0 = 0 at the start
    steps = np.diff(bias, axis=0)
    for axis in range(6):
        s = (q_r if axis < 3 else q_v) * math.sqrt(DT)
        d = steps[:, axis]
        assert abs(d.mean()) < 4 * s / math.sqrt(d.size)
        assert abs(d.var(ddof=1) - s**2) < 4 * s**2 * math.sqrt(2.0 / (d.size - 1))


def test_a_whole_step_sensor_delay_shifts_the_reported_stream_exactly():
    _, frames = fly(VehicleProfile(sensor_delay_ms=60.0), steady, 200)
    true = [f[0] for f in frames]
    seen = [f[1] for f in frames]
    r0, v0 = true[0][:3], true[0][3:]
    for j in range(4):  # before the start: a vehicle that came to (r0, v0) at v0, 60 ms late like the rest
        assert np.allclose(seen[j], np.concatenate([r0 + v0 * (j - 3) * DT, v0]), rtol=0, atol=1e-9)
    assert all(np.array_equal(seen[j], true[j - 3]) for j in range(3, len(frames)))
    assert not np.array_equal(seen[-1], true[-1])


def test_a_fractional_sensor_delay_interpolates_between_frames():
    _, frames = fly(VehicleProfile(sensor_delay_ms=50.0), steady, 100)  # 2.5 steps
    true = np.array([f[0] for f in frames])
    seen = np.array([f[1] for f in frames])
    expected = 0.5 * (true[1:-2] + true[:-3])
    assert np.allclose(seen[3:], expected, rtol=0, atol=1e-9)
    r0, v0 = true[0][:3], true[0][3:]
    for j in range(3):  # 50 ms late from the first frame on, along v0 before the start
        assert np.allclose(seen[j], np.concatenate([r0 + v0 * (j * DT - 0.05), v0]), rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- bounds
def test_bounded_commands_never_pass_a_bound_and_free_ones_pass_unchanged():
    rng = np.random.default_rng(7)
    t_min, t_max, tilt = 5.0, 25.0, 20.0
    for u in rng.normal(0.0, 15.0, (5000, 3)) * rng.uniform(0.0, 2.0, (5000, 1)):
        out, clipped = bound_command(u, t_min, t_max, tilt)
        norm = np.linalg.norm(out)
        assert t_min * (1 - 1e-15) <= norm <= t_max * (1 + 1e-15)
        assert math.degrees(math.acos(min(1.0, out[2] / norm))) <= tilt + 1e-9
        inside = t_min <= np.linalg.norm(u) <= t_max and math.degrees(math.acos(u[2] / np.linalg.norm(u))) <= tilt
        assert clipped != inside
        if inside:
            assert np.array_equal(out, u)
    assert np.array_equal(bound_command(np.zeros(3), t_min)[0], [0.0, 0.0, t_min])
    assert np.array_equal(bound_command([0.0, 0.0, -4.0], tilt_max_deg=30.0)[0], [0.0, 0.0, 4.0])


def test_saturation_is_counted_said_once_and_the_thrust_flown_stays_bounded():
    t_max = 15.0
    profile = VehicleProfile(thrust_max=t_max, thrust_lag_ms=40.0, tilt_max_deg=10.0)
    big = (3.0, 0.0, -20.0)  # 29.8 m/s^2, tilted ~6 deg
    command = lambda j: big if j % 10 < 4 else (0.0, 0.0, 0.0)  # noqa: E731
    v, _ = fly(profile, command, 200)
    assert all(np.linalg.norm(out) <= t_max * (1 + 1e-12) for out in v.engine_outputs)
    assert max(np.linalg.norm(out) for out in v.engine_outputs) > 0.99 * t_max  # it did reach the bound
    assert v.saturated_steps == sum(command(j) == big for j in range(200)) == 80
    assert [t for t in v.texts if "Thrust bound" in t] == ["Thrust bound reached: command clipped"]


# ----------------------------------------------------------------------------- engine
def test_the_lag_moments_line_has_the_exponentials_mean_and_first_moment():
    tau = 0.05

    def moment(order: int, h: float) -> float:
        return quad(lambda s: s**order * math.exp(-s / tau), 0, h, epsabs=0, epsrel=1e-13)[0]

    for x in (1e-3, 0.1, 0.4, 1.0):
        h = tau * x
        p, q, decay = lag_moments(h, tau)
        assert p * h + q * h * h / 2 == pytest.approx(moment(0, h), rel=1e-10)
        assert p * h * h / 2 + q * h**3 / 3 == pytest.approx(moment(1, h), rel=1e-8)
        assert decay == math.exp(-h / tau)
        assert 0.0 <= p + q * h <= decay and p <= 1.0  # between the command (0) and the start (1)


def test_the_lag_step_response_is_one_minus_exp():
    tau = 0.05
    act = Actuator(VehicleProfile(thrust_lag_ms=50.0, thrust_scale=1.1, misalignment_deg=1.0), RATE)
    a, b = np.array([0.0, 0.0, 10.0]), np.array([2.0, -1.0, 20.0])
    act.latch(a, 0)
    act.pieces(0.0)
    assert np.array_equal(act.output, a)  # steady state on the first command
    for k in range(1, 30):
        act.latch(b, 20 * k)
        act.pieces(k * DT)
        t = k * DT
        step = 1.0 - math.exp(-t / tau)
        assert np.allclose(act.output, a + (b - a) * step, rtol=0, atol=1e-12)
        expected = 1.1 * misalignment_matrix(1.0, 0.0) @ (a + (b - a) * step)
        assert np.allclose(act.true_thrust(), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("lag_ms", [0.0, 50.0])
def test_the_engine_counts_the_energy_of_the_true_thrust(lag_ms):
    """1/2 int |u|^2 of s R a(t), against quadrature of the exact exponential response."""
    tau = lag_ms / 1000.0
    profile = VehicleProfile(thrust_lag_ms=lag_ms, thrust_scale=1.05, misalignment_deg=0.5)
    act = Actuator(profile, RATE)
    gain = 1.05 * misalignment_matrix(0.5, 0.0)
    commands = [np.array([0.0, 0.0, 10.0]), np.array([2.0, -1.0, 20.0]), np.array([0.5, 0.5, 12.0])] * 4
    expected, output = 0.0, commands[0]
    for k, c in enumerate(commands):
        act.latch(c, 20 * k)
        act.pieces(k * DT)
        start = output

        def size2(s, c=c, start=start):
            a = c + (start - c) * math.exp(-s / tau) if tau else c
            u = gain @ a
            return float(u @ u)

        expected += 0.5 * quad(size2, 0.0, DT, epsabs=0, epsrel=1e-12)[0]
        output = c + (start - c) * math.exp(-DT / tau) if tau else c
    assert act.energy == pytest.approx(expected, rel=1e-11)


def test_misalignment_tilts_by_the_angle_towards_the_azimuth():
    r = misalignment_matrix(2.0, 90.0)  # towards east
    up = r @ [0.0, 0.0, 1.0]
    assert np.allclose(up, [math.sin(math.radians(2.0)), 0.0, math.cos(math.radians(2.0))], atol=1e-15)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-15)


def _reference_flight(profile: VehicleProfile, commands: np.ndarray, t_end: float):
    """DOP853 (rtol 1e-12) of r, v and the engine state a, tau a' = c(t) - a, u = s R a;
    command k is latched at k dt and reaches the engine at k dt + delay."""
    vehicle = profile.true_vehicle(FALCON9)
    tau, delay = profile.thrust_lag_ms / 1000.0, profile.thrust_delay_ms / 1000.0
    gain = profile.thrust_scale * misalignment_matrix(profile.misalignment_deg, profile.misalignment_az_deg)
    switches = np.arange(len(commands)) * DT + delay
    y = np.concatenate([[300.0, -200.0, 9000.0], [-30.0, 20.0, -400.0], commands[0]])
    edges = np.unique(np.concatenate([[0.0], switches[(switches > 0) & (switches < t_end)], [t_end]]))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        c = commands[np.searchsorted(switches, a, side="right") - 1] if a >= switches[0] else commands[0]

        def rhs(_t, s, c=c):
            f = perturbation(s[:3], s[3:6], np.zeros(2), vehicle)
            return np.concatenate([s[3:6], f + gain @ s[6:], (c - s[6:]) / tau])

        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-10).y[:, -1]
    return y


ENGINES = [
    VehicleProfile(thrust_lag_ms=50.0, thrust_delay_ms=30.0, thrust_scale=1.05, misalignment_deg=2.0,
                   misalignment_az_deg=30.0, mass_factor=1.05, cd_factor=1.2, area_factor=0.9),
    VehicleProfile(thrust_lag_ms=5.0, thrust_delay_ms=30.0),  # four pieces per step
]


@pytest.mark.parametrize("profile", ENGINES, ids=["lag50+errors", "lag5"])
def test_engine_and_model_errors_fly_like_an_independent_integration(profile):
    sp = lambda j: (2.0 * math.sin(0.1 * j), -1.5 * math.cos(0.07 * j), -10.0 + 3.0 * math.sin(0.05 * j))  # noqa: E731
    steps = 150
    v, frames = fly(profile, sp, steps)
    commands = np.array([setpoint_ned_to_thrust_enu(np.array(sp(j))) for j in range(steps)])
    y = _reference_flight(profile, commands, steps * DT)
    # The engine's exponential is flown as lines of the same mean and first moment: the
    # thrust's effect on r and v is exact at every step; what differs is the drag along
    # the path inside a step (its Jacobian ~0.01 /s here) and round-off: ~4e-11 m seen.
    assert np.allclose(frames[-1][0][:3], y[:3], rtol=0, atol=1e-9)
    assert np.allclose(frames[-1][0][3:], y[3:6], rtol=0, atol=1e-10)
    assert np.allclose(v.actuator.output, y[6:], rtol=0, atol=1e-10)
    # A 1.5-step transport delay: the newest setpoint to reach the engine over each step
    # is the one answering the frame two steps back (the first one until then).
    first = frames[0][3]
    assert [sp_ms for _, _, sp_ms, _ in frames[1:4]] == [first, first, first + 20]
    assert all(sp_ms == ms - 40 for _, _, sp_ms, ms in frames[3:])
