"""Perturbation models against tables, independent integrations and finite differences."""
import importlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.model.gusts import GustProfile
from mavguide.model.physics import (
    Environment,
    gravity,
    isa_density,
    perturbation,
    perturbation_jacobians,
    perturbation_packed,
    physics_params,
)
from mavguide.model.vehicle import FALCON9, G0, GM, LAPSE, R_EARTH, R_GAS, RHO0, T0, Vehicle

# The package re-exports the vector function ``perturbation``, which shadows its submodule
# of compiled kernels of the same name: take the module itself.
compiled = importlib.import_module("mavguide.model.perturbation")


@pytest.mark.parametrize("z, rho_table", [(0.0, 1.2250), (5000.0, 0.73643), (10000.0, 0.41351)])
def test_isa_density_matches_standard_atmosphere_table(z, rho_table):
    # The table (US Standard Atmosphere 1976) uses R = 287.053; the pinned
    # R = 287.1 (docs/design.md) shifts the exponent, worth 0.17 % at 10 km.
    assert isa_density(z) == pytest.approx(rho_table, rel=2e-3)


def test_isa_density_solves_the_hydrostatic_equation():
    # Independent: integrate dp/dz = -rho g0 with p = rho R T(z), T = T0 - L z.
    p0 = RHO0 * R_GAS * T0
    sol = solve_ivp(lambda z, p: -p / (R_GAS * (T0 - LAPSE * z)) * G0, (0, 10_000), [p0],
                    rtol=1e-12, atol=1e-9, dense_output=True)
    for z in (1000.0, 5000.0, 9000.0):
        rho = sol.sol(z)[0] / (R_GAS * (T0 - LAPSE * z))
        assert isa_density(z) == pytest.approx(rho, rel=1e-9)


def test_gravity_at_the_surface_and_inverse_square():
    assert gravity(0.0) == pytest.approx(-GM / R_EARTH**2)
    assert gravity(0.0) == pytest.approx(-9.8203, abs=1e-4)
    assert gravity(R_EARTH) == pytest.approx(gravity(0.0) / 4)


def test_drag_opposes_velocity_and_wind_pushes_along_the_gust():
    # The push model's gust force; the airspeed model is tested in test_wind_model.py.
    f_still = perturbation([0, 0, 1000.0], [0, 0, 0], [0, 0])
    assert f_still[:2] == pytest.approx([0, 0]) and f_still[2] == pytest.approx(gravity(1000.0))
    v = np.array([30.0, -20.0, -300.0])
    drag = perturbation([0, 0, 1000.0], v, [0, 0]) - f_still
    assert np.all(np.sign(drag) == -np.sign(v))
    k = FALCON9.drag_factor * isa_density(1000.0)
    expected = -k * np.linalg.norm(v) * np.array(FALCON9.areas) * v
    assert drag == pytest.approx(expected, rel=1e-12)
    push = perturbation([0, 0, 1000.0], [0, 0, 0], [10.0, -5.0], wind_model="push") - f_still
    assert push == pytest.approx([k * 110.16 * 100, -k * 110.16 * 25, 0.0], rel=1e-12)


def test_perturbation_is_vectorised_like_a_loop():
    rng = np.random.default_rng(1)
    r = rng.uniform([-1000, -1000, 0], [1000, 1000, 10000], (50, 3))
    v = rng.uniform(-300, 300, (50, 3))
    w = rng.uniform(-10, 10, (50, 2))
    batch = perturbation(r, v, w)
    for k in range(50):
        assert batch[k] == pytest.approx(perturbation(r[k], v[k], w[k]), rel=1e-14)


def test_jacobians_match_central_finite_differences():
    rng = np.random.default_rng(2)
    r = rng.uniform([-1000, -1000, 100], [1000, 1000, 10000], (5, 3))
    v = rng.uniform(-300, 300, (5, 3))
    w = rng.uniform(-10, 10, (5, 2))
    dfdr, dfdv = perturbation_jacobians(r, v, w)
    for k in range(5):
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1e-3 * max(1.0, abs(r[k, j]))
            num_r = (perturbation(r[k] + e, v[k], w[k]) - perturbation(r[k] - e, v[k], w[k])) / (2 * e[j])
            assert dfdr[k, :, j] == pytest.approx(num_r, rel=1e-6, abs=1e-12)
            e = np.zeros(3)
            e[j] = 1e-4 * max(1.0, abs(v[k, j]))
            num_v = (perturbation(r[k], v[k] + e, w[k]) - perturbation(r[k], v[k] - e, w[k])) / (2 * e[j])
            assert dfdv[k, :, j] == pytest.approx(num_v, rel=1e-6, abs=1e-12)


def test_environment_takes_the_gust_of_each_instant():
    gusts = GustProfile([2.0], [[0.0, 0.0], [10.0, 0.0]])
    env = Environment(Vehicle(), gusts)
    r = np.array([[0, 0, 500.0]] * 3)
    v = np.zeros((3, 3))
    f = env.accel(np.array([1.0, 2.0, 2.0]), r, v, left=np.array([False, True, False]))
    assert f[0, 0] == 0.0 and f[1, 0] == 0.0 and f[2, 0] > 0.0


@pytest.mark.parametrize("wind_model", ["push", "airspeed"])
def test_a_steps_ends_are_the_accelerations_of_the_array_call(wind_model):
    """``step_accel`` (the observer's, every step) gives the numbers of ``accel`` on the stacked ends."""
    gusts = GustProfile([1.0, 2.5], [[3.0, -1.0], [-6.0, 4.0], [9.0, 2.0]])
    env = Environment(Vehicle(), gusts, wind_model)
    r, v, _ = random_states(5, 20)
    for k, (t0, t1) in enumerate([(0.5, 1.0), (1.0, 1.02), (2.48, 2.5), (2.5, 2.52), (0.0, 3.0)] * 2):
        f = env.step_accel(t0, r[2 * k], v[2 * k], t1, r[2 * k + 1], v[2 * k + 1])
        expected = env.accel(np.array([t0, t1]), r[2 * k:2 * k + 2], v[2 * k:2 * k + 2], left=np.array([False, True]))
        np.testing.assert_array_equal(f, expected)


# ------------------------------------------------------- the one compiled perturbation
def numpy_perturbation(r, v, w, vehicle=FALCON9):
    """Eq. 40 (the push model) written independently with numpy from the pinned constants."""
    z = r[..., 2]
    rho = RHO0 * (1.0 - LAPSE * z / T0) ** (G0 / (LAPSE * R_GAS) - 1.0)
    k = vehicle.cd / (2.0 * vehicle.mass) * rho
    areas = np.array([vehicle.area_x, vehicle.area_y, vehicle.area_z])
    speed = np.linalg.norm(v, axis=-1)
    drag = -(k * speed)[..., None] * areas * v
    wind = np.zeros_like(drag)
    wind[..., :2] = k[..., None] * areas[:2] * np.abs(w) * w
    grav = np.zeros_like(drag)
    grav[..., 2] = -GM / (R_EARTH + z) ** 2
    return drag + wind + grav


def random_states(seed, n):
    rng = np.random.default_rng(seed)
    return (rng.uniform([-1000, -1000, 0], [1000, 1000, 11000], (n, 3)),
            rng.uniform(-400, 400, (n, 3)), rng.uniform(-10, 10, (n, 2)))


def test_compiled_perturbation_matches_an_independent_numpy_expression():
    r, v, w = random_states(4, 300)
    vehicle = Vehicle(mass=2.0e4, cd=1.1, area_x=30.0, area_y=45.0, area_z=4.0)
    for veh in (FALCON9, vehicle):
        phys = physics_params(veh, "push")
        expected = numpy_perturbation(r, v, w, veh)
        scalar = np.array([compiled.perturbation(r[k, 2], *v[k], *w[k], phys) for k in range(len(r))])
        np.testing.assert_allclose(scalar, expected, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(perturbation(r, v, w, veh, "push"), expected, rtol=1e-13, atol=1e-15)


def test_numpy_api_broadcasts_leading_dimensions():
    r, v, w = random_states(5, 6)
    r_grid = np.broadcast_to(r[:, None, :], (6, 4, 3))  # (6, 4, 3) positions, one v per column
    v_col = v[:4]  # (4, 3)
    out = perturbation(r_grid, v_col, w[0], wind_model="push")
    assert out.shape == (6, 4, 3)
    np.testing.assert_allclose(out, numpy_perturbation(r_grid, np.broadcast_to(v_col, (6, 4, 3)),
                                                       np.broadcast_to(w[0], (6, 4, 2))), rtol=1e-13, atol=1e-15)
    assert perturbation(r[0], v[0], w[0]).shape == (3,)


def test_packing_follows_the_documented_layout():
    veh = Vehicle(mass=1.0e3, cd=0.5, area_x=1.0, area_y=2.0, area_z=3.0)
    phys = physics_params(veh, "push")
    assert phys.shape == (compiled.SIZE,)
    assert phys[compiled.I_KD] == veh.drag_factor
    assert list(phys[compiled.I_AREA_X:compiled.I_AREA_Z + 1]) == [1.0, 2.0, 3.0]
    assert (phys[compiled.I_GM], phys[compiled.I_R_EARTH], phys[compiled.I_RHO0]) == (GM, R_EARTH, RHO0)
    assert phys[compiled.I_LAPSE_T0] == LAPSE / T0
    assert phys[compiled.I_EXPONENT] == pytest.approx(G0 / (LAPSE * R_GAS) - 1.0, rel=1e-15)
    assert phys[compiled.I_WIND_MODEL] == compiled.WIND_PUSH
    assert np.array_equal(Environment(veh, wind_model="push").params, phys)
    assert physics_params(veh, "airspeed")[compiled.I_WIND_MODEL] == compiled.WIND_AIRSPEED


def test_compiled_perturbation_is_nan_above_the_isa_range():
    f = compiled.perturbation(5.0e4, 0.0, 0.0, -10.0, 0.0, 0.0, physics_params(FALCON9))
    assert np.isnan(f[2])


def test_jacobians_match_finite_differences_of_the_compiled_function():
    r, v, w = random_states(6, 5)
    r[:, 2] += 100.0
    phys = physics_params(FALCON9)
    dfdr, dfdv = perturbation_jacobians(r, v, w)

    def f(rk, vk, wk):
        return np.array(compiled.perturbation(rk[2], *vk, *wk, phys))

    for k in range(5):
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1e-3 * max(1.0, abs(r[k, j]))
            num_r = (f(r[k] + e, v[k], w[k]) - f(r[k] - e, v[k], w[k])) / (2 * e[j])
            assert dfdr[k, :, j] == pytest.approx(num_r, rel=1e-6, abs=1e-12)
            e = np.zeros(3)
            e[j] = 1e-4 * max(1.0, abs(v[k, j]))
            num_v = (f(r[k], v[k] + e, w[k]) - f(r[k], v[k] - e, w[k])) / (2 * e[j])
            assert dfdv[k, :, j] == pytest.approx(num_v, rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("wind_model", ["push", "airspeed"])
def test_rows_given_as_rows_equal_the_broadcast_path(wind_model):
    """The closed loop's rows (contiguous, one per state) skip the broadcasting: the same numbers as
    rows that must be broadcast and copied first (a strided view, a single state against many winds)."""
    rng = np.random.default_rng(3)
    r = rng.uniform([-1e3, -1e3, 0.0], [1e3, 1e3, 3e4], (5, 3))
    v = rng.uniform(-300.0, 300.0, (5, 3))
    w = rng.uniform(-20.0, 20.0, (5, 2))
    phys = physics_params(FALCON9, wind_model)
    direct = perturbation_packed(r, v, w, phys)
    strided = perturbation_packed(np.repeat(r, 2, axis=0)[::2], v, w, phys)
    one_by_one = np.array([perturbation_packed(r[i], v[i], w[i], phys) for i in range(5)])
    np.testing.assert_array_equal(direct, strided)
    np.testing.assert_array_equal(direct, one_by_one)
