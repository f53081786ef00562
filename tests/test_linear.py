"""Closed forms of Sec. 2 against independent numerics (integrators, brute force, FD)."""
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import minimize_scalar

from mavguide.guidance.planning.linear import (
    Forcing,
    autonomous_quartic,
    autonomous_time,
    coefficients,
    cost,
    final_hamiltonian,
    hamiltonian_and_slope,
    linear_trajectory,
    solve_nonautonomous_time,
)

VF = np.array([0.0, 0.0, -0.1])
RF = np.zeros(3)


def random_case(rng):
    r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000])
    v0 = rng.uniform([-100, -100, -500], [100, 100, -300])
    f = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-10, -8)])
    return r0, v0, f


def fly(control, f_of_t, T, r0, v0):
    """Independent tight-tolerance integration of r'' = f(t) + a_c(t)."""
    sol = solve_ivp(lambda t, y: np.concatenate([y[3:], f_of_t(t) + control(t)]), (0, T),
                    np.concatenate([r0, v0]), method="DOP853", rtol=1e-13, atol=1e-10)
    return sol.y[:3, -1], sol.y[3:, -1]


def test_autonomous_solution_meets_all_four_boundary_conditions():
    rng = np.random.default_rng(10)
    for _ in range(10):
        r0, v0, f = random_case(rng)
        T = autonomous_time(r0, v0, RF, VF, f)
        a0, a1 = coefficients(T, r0, v0, RF, VF, f * T, 0.5 * f * T * T)
        r, v = linear_trajectory(np.array([0.0, T]), r0, v0, a0, a1, Forcing.constant(f))
        assert r[0] == pytest.approx(r0, rel=1e-12) and v[0] == pytest.approx(v0, rel=1e-12)
        scale_r, scale_v = np.linalg.norm(r0), np.linalg.norm(v0)
        assert np.linalg.norm(r[1] - RF) <= 1e-9 * scale_r
        assert np.linalg.norm(v[1] - VF) <= 1e-9 * scale_v
        r_T, v_T = fly(lambda t, a0=a0, a1=a1: -(a0 + a1 * t), lambda t, f=f: f, T, r0, v0)
        assert np.linalg.norm(r_T - RF) <= 1e-9 * scale_r
        assert np.linalg.norm(v_T - VF) <= 1e-9 * scale_v


def test_quartic_is_twice_T4_times_the_final_hamiltonian():
    rng = np.random.default_rng(11)
    for _ in range(10):
        r0, v0, f = random_case(rng)
        poly = autonomous_quartic(r0, v0, RF, VF, f)
        for T in rng.uniform(5, 200, 5):
            a0, a1 = coefficients(T, r0, v0, RF, VF, f * T, 0.5 * f * T * T)
            H = final_hamiltonian(T, VF, a0, a1, f)
            assert np.polyval(poly, T) == pytest.approx(2 * T**4 * H, rel=1e-9, abs=1e-9 * T**4)


def test_autonomous_time_is_the_brute_force_minimiser_of_the_cost():
    rng = np.random.default_rng(12)
    for _ in range(20):
        r0, v0, f = random_case(rng)

        def J(T, r0=r0, v0=v0, f=f):
            return cost(T, *coefficients(T, r0, v0, RF, VF, f * T, 0.5 * f * T * T))

        grid = np.linspace(1.0, 400.0, 4000)
        k = int(np.argmin([J(T) for T in grid]))
        best = minimize_scalar(J, bracket=(grid[k - 1], grid[k], grid[k + 1]), tol=1e-12)
        assert autonomous_time(r0, v0, RF, VF, f) == pytest.approx(best.x, rel=1e-6)


def test_autonomous_time_picks_the_cheapest_of_several_roots():
    # Target above and behind: the quartic has more than one positive root here.
    r0, v0, f = np.array([0.0, 0.0, 100.0]), np.array([0.0, 0.0, 40.0]), np.array([0.0, 0.0, -9.8])
    roots = np.roots(autonomous_quartic(r0, v0, RF, VF, f))
    positive = roots[(abs(roots.imag) < 1e-9) & (roots.real > 0)].real
    T = autonomous_time(r0, v0, RF, VF, f)
    costs = [cost(t, *coefficients(t, r0, v0, RF, VF, f * t, 0.5 * f * t * t)) for t in positive]
    assert cost(T, *coefficients(T, r0, v0, RF, VF, f * T, 0.5 * f * T * T)) == pytest.approx(min(costs))


def test_autonomous_time_without_a_minimum_raises():
    with pytest.raises(ValueError, match="no positive optimal time"):
        # No gravity and moving away from the pad: waiting longer is always cheaper.
        autonomous_time([0, 0, 100.0], [0, 0, 10.0], RF, VF, np.zeros(3))


# A time-varying forcing with closed-form integrals.
C0, C1, C2, OMEGA = np.array([0.3, -0.2, -9.8]), np.array([0.5, 0.2, 0.4]), np.array([1e-3, -2e-3, 4e-3]), 0.3


def f_smooth(t):
    return C0 + C1 * np.sin(OMEGA * t) + C2 * t * t


def F_smooth(t):
    return C0 * t + C1 * (1 - np.cos(OMEGA * t)) / OMEGA + C2 * t**3 / 3


def Phi_smooth(t):
    return C0 * t * t / 2 + C1 * (t / OMEGA - np.sin(OMEGA * t) / OMEGA**2) + C2 * t**4 / 12


def test_analytic_integrals_of_the_test_forcing():
    for T in (3.0, 17.0, 44.0):
        assert F_smooth(T) == pytest.approx([quad(lambda s, i=i: f_smooth(s)[i], 0, T, epsabs=1e-13)[0]
                                             for i in range(3)], rel=1e-10)
        assert Phi_smooth(T) == pytest.approx([quad(lambda s, i=i: F_smooth(s)[i], 0, T, epsabs=1e-13)[0]
                                               for i in range(3)], rel=1e-10)


def test_nonautonomous_solution_meets_all_four_boundary_conditions():
    rng = np.random.default_rng(13)
    for _ in range(5):
        r0, v0, _ = random_case(rng)
        T = rng.uniform(30, 60)
        a0, a1 = coefficients(T, r0, v0, RF, VF, F_smooth(T), Phi_smooth(T))
        r_T, v_T = fly(lambda t, a0=a0, a1=a1: -(a0 + a1 * t), f_smooth, T, r0, v0)
        assert np.linalg.norm(r_T - RF) <= 1e-9 * np.linalg.norm(r0)
        assert np.linalg.norm(v_T - VF) <= 1e-9 * np.linalg.norm(v0)


def test_optimal_time_condition_dJ_dT_equals_the_final_hamiltonian():
    # J'(T) = 0 (Eq. 27) is the free-final-time condition H(T) = 0: check dJ/dT = H(T).
    r0, v0 = np.array([400.0, -300.0, 9000.0]), np.array([20.0, 40.0, -380.0])

    def J(T):
        return cost(T, *coefficients(T, r0, v0, RF, VF, F_smooth(T), Phi_smooth(T)))

    for T in (30.0, 40.0, 47.0, 60.0):
        h = 1e-4
        dJ = (J(T + h) - J(T - h)) / (2 * h)
        H = final_hamiltonian(T, VF, *coefficients(T, r0, v0, RF, VF, F_smooth(T), Phi_smooth(T)), f_smooth(T))
        assert dJ == pytest.approx(H, rel=1e-6, abs=1e-6)


def piecewise_linear_case():
    """A piecewise-linear forcing with a jump at t = 20 (a doubled node)."""
    t = np.array([0.0, 10.0, 20.0, 20.0, 35.0, 50.0])
    f = np.array([[0.2, 0.1, -9.9], [0.1, -0.1, -9.7], [0.0, 0.2, -9.6],
                  [0.5, -0.3, -9.6], [0.4, -0.2, -9.5], [0.3, 0.0, -9.8]])
    return t, f


def f_piecewise(s, t, f):
    """Reference evaluation: the interpolant just right of each node, held past the end."""
    if s >= t[-1]:
        return f[-1]
    k = np.searchsorted(t, s, side="right") - 1
    return f[k] + (f[k + 1] - f[k]) * (s - t[k]) / (t[k + 1] - t[k])


def test_linear_forcing_integrals_are_exact_for_piecewise_linear_f_with_a_jump():
    t, f = piecewise_linear_case()
    forcing = Forcing.from_samples(t, f, "linear")
    for T in (7.0, 20.0, 26.5, 50.0, 58.0):
        F_ref = [quad(lambda s, i=i: f_piecewise(s, t, f)[i], 0, T, points=[10, 20, 35, 50], epsabs=1e-13)[0]
                 for i in range(3)]
        Phi_ref = [quad(lambda u, i=i: quad(lambda s: f_piecewise(s, t, f)[i], 0, u, points=[10, 20, 35, 50],
                                            epsabs=1e-13)[0],
                        0, T, points=[10, 20, 35, 50], epsabs=1e-12)[0] for i in range(3)]
        f_T, F_T, Phi_T = forcing.at(np.array([T]))
        assert f_T[0] == pytest.approx(f_piecewise(T, t, f), rel=1e-12)
        assert F_T[0] == pytest.approx(F_ref, rel=1e-10)
        assert Phi_T[0] == pytest.approx(Phi_ref, rel=1e-9)
        scalar = forcing.at_time(T)
        assert scalar[2] == pytest.approx(Phi_T[0], rel=1e-14)


def test_rectangle_rule_is_exact_for_the_piecewise_constant_interpolant():
    t = np.array([0.0, 5.0, 9.0, 15.0])
    f = np.array([[1.0, 0, 0], [2.0, 0, 0], [-1.0, 0, 0], [0.5, 0, 0]])
    forcing = Forcing.from_samples(t, f, "rectangle")
    # int_0^15 = 5*1 + 4*2 + 6*(-1); Phi(15) = int of the piecewise-linear F.
    assert forcing.F[-1, 0] == pytest.approx(7.0)
    def F_at(s):
        return quad(lambda u: f[np.searchsorted(t, u, side="right") - 1, 0], 0, s, points=[5, 9])[0]

    assert forcing.Phi[-1, 0] == pytest.approx(quad(F_at, 0, 15, points=[5, 9])[0], rel=1e-10)


def test_nonautonomous_time_is_the_brute_force_minimiser_of_the_cost():
    t, f = piecewise_linear_case()
    forcing = Forcing.from_samples(t, f, "linear")
    r0, v0 = np.array([200.0, -100.0, 8500.0]), np.array([-20.0, 30.0, -350.0])

    def J(T):
        _, F_T, Phi_T = forcing.at(np.array([T]))
        return cost(T, *coefficients(T, r0, v0, RF, VF, F_T[0], Phi_T[0]))

    grid = np.linspace(20.0, 80.0, 2000)
    k = int(np.argmin([J(T) for T in grid]))
    best = minimize_scalar(J, bracket=(grid[k - 1], grid[k], grid[k + 1]), tol=1e-12)
    for guess in (0.8 * best.x, best.x, 1.2 * best.x):
        T, found = solve_nonautonomous_time(r0, v0, RF, VF, forcing, guess)
        assert found and T == pytest.approx(best.x, rel=1e-6)


def test_hamiltonian_slope_matches_finite_differences():
    t, f = piecewise_linear_case()
    forcing = Forcing.from_samples(t, f, "linear")
    r0, v0 = np.array([200.0, -100.0, 8500.0]), np.array([-20.0, 30.0, -350.0])
    for T in (27.0, 44.0, 61.0):
        H, dH = hamiltonian_and_slope(T, r0, v0, RF, VF, forcing)
        h = 1e-5
        fd = (hamiltonian_and_slope(T + h, r0, v0, RF, VF, forcing)[0]
              - hamiltonian_and_slope(T - h, r0, v0, RF, VF, forcing)[0]) / (2 * h)
        assert dH == pytest.approx(fd, rel=1e-6)


def test_cubic_forcing_is_exact_for_quadratics_on_uneven_nodes_with_a_jump():
    # Two quadratic pieces with a jump at t = 12 (doubled node), uneven spacing.
    t = np.array([0.0, 1.5, 4.0, 6.0, 9.5, 12.0, 12.0, 13.0, 17.0, 20.0, 26.0])
    qa = np.array([[0.2, -0.1, -9.8], [0.03, 0.01, -0.02], [-0.004, 0.002, 0.001]])
    qb = np.array([[1.0, 0.5, -9.0], [-0.05, 0.02, 0.01], [0.001, -0.003, 0.0005]])

    def piece(s):
        q = qa if s < 12.0 else qb
        return q[0] + q[1] * s + q[2] * s * s

    f = np.array([piece(s) if k != 5 else qa[0] + qa[1] * 12 + qa[2] * 144 for k, s in enumerate(t)])
    forcing = Forcing.from_samples(t, f, "cubic")
    for T in (0.7, 5.1, 11.99, 12.0, 15.3, 26.0):
        F_ref = [quad(lambda s, i=i: piece(s)[i], 0, T, points=[12.0], epsabs=1e-14)[0] for i in range(3)]
        Phi_ref = [quad(lambda u, i=i: quad(lambda s: piece(s)[i], 0, u, points=[12.0], epsabs=1e-14)[0],
                        0, T, points=[12.0], epsabs=1e-13)[0] for i in range(3)]
        f_T, F_T, Phi_T, slope = forcing.at_time(T)
        assert f_T == pytest.approx(piece(T), rel=1e-12, abs=1e-14)
        assert F_T == pytest.approx(F_ref, rel=1e-11, abs=1e-12)
        assert Phi_T == pytest.approx(Phi_ref, rel=1e-10, abs=1e-10)
        q = qa if T < 12.0 else qb
        if T < t[-1]:  # from the last node on, f is held: slope 0
            assert slope == pytest.approx(q[1] + 2 * q[2] * T, rel=1e-10, abs=1e-13)


def test_cubic_forcing_converges_at_fourth_order_on_a_smooth_forcing():
    errors = []
    for n in (21, 41, 81):
        t = np.linspace(0.0, 44.0, n)
        forcing = Forcing.from_samples(t, np.array([f_smooth(s) for s in t]), "cubic")
        errors.append(np.abs(forcing.Phi[-1] - Phi_smooth(44.0)).max())
    assert errors[0] / errors[1] == pytest.approx(16.0, rel=0.3)
    assert errors[1] / errors[2] == pytest.approx(16.0, rel=0.3)
