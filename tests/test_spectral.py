"""Spectral (Chebyshev-Lobatto) integration of Algorithm 1, and batched planning.

The integration matrices against exact polynomial integrals, the forcing against
adaptive quadrature, the plans against the cubic method and against an independent
DOP853 flight of the true dynamics, warm starts, and plan_landings against one
plan_landing per case.
"""
import numpy as np
import pytest
from numpy.polynomial import Polynomial
from numpy.polynomial import chebyshev as C
from scipy.integrate import quad

from mavguide.guidance.planning import _chebyshev as cheb
from mavguide.guidance.planning import _kernels
from mavguide.guidance.planning import _pieces as pieces
from mavguide.guidance.planning.algorithm1 import (
    STATUS_CONVERGED,
    STATUS_FAILED,
    PlanOptions,
    plan_landing,
    spectral_forcing,
)
from mavguide.guidance.planning.batch import plan_landings
from mavguide.guidance.planning.linear import Forcing
from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import Environment
from mavguide.truth.evaluate import errors_at_end, evaluate_plan, simulate

R0, V0 = np.array([300.0, -200.0, 9000.0]), np.array([-30.0, 20.0, -400.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])
SPECTRAL = PlanOptions(integration="spectral")
CUBIC = PlanOptions(integration="cubic")


def _piece(a, b, n):
    t = np.empty(n + 1)
    cheb.segment_nodes(a, b, n, t, 0)
    return t


@pytest.mark.parametrize("n", [1, 2, 5, 8, 16, 33, 64])
def test_integration_matrices_are_exact_for_polynomials_of_the_degree(n):
    rng = np.random.default_rng(n)
    a, b = 3.0, 3.0 + 7.5
    t = _piece(a, b, n)
    polys = [Polynomial(rng.normal(size=n + 1), domain=[a, b], window=[-1, 1]) for _ in range(3)]
    f = np.column_stack([p(t) for p in polys])
    F, Phi = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    F[0], Phi[0] = [1.0, -2.0, 0.5], [4.0, 0.0, -1.0]
    coef = np.zeros((n + 1, 3))
    cheb.segment_integrate(t, f, 0, n, cheb.tables(), F, Phi, coef, np.empty((3, n + 1)))
    for i, p in enumerate(polys):
        P1 = p.integ(lbnd=a)
        P2 = P1.integ(lbnd=a)
        scale = np.max(np.abs(P2(t))) + 1.0
        np.testing.assert_allclose(F[:, i], F[0, i] + P1(t), rtol=0, atol=1e-12 * (np.max(np.abs(P1(t))) + 1))
        np.testing.assert_allclose(Phi[:, i], Phi[0, i] + F[0, i] * (t - a) + P2(t), rtol=0, atol=1e-12 * scale)
        # The coefficients are those of the interpolant (the polynomial itself).
        np.testing.assert_allclose(coef[:, i], p.convert(kind=C.Chebyshev, domain=[a, b], window=[-1, 1]).coef,
                                   atol=1e-11 * np.max(np.abs(coef[:, i])))


def test_coefficient_matrix_inverts_the_chebyshev_vandermonde():
    for n in (1, 4, 17, 64):
        V = C.chebvander(cheb.lobatto_points(n), n)
        np.testing.assert_allclose(cheb.coefficient_matrix(n) @ V, np.eye(n + 1), atol=1e-13)


def test_values_integrals_and_slope_between_nodes_are_those_of_the_polynomial():
    rng = np.random.default_rng(7)
    n, a, b = 11, 2.0, 5.5
    t = _piece(a, b, n)
    coef = rng.normal(size=(n + 1, 3))
    F, Phi = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    F[0], Phi[0] = [1, 2, 3], [4, 5, 6]
    out = np.empty((4, 3))
    half = (b - a) / 2
    for T in (a, 2.7, 4.1, b):
        cheb.segment_at(t, F, Phi, coef, 0, n, T, out)
        x = (T - a) / half - 1
        np.testing.assert_allclose(out[0], C.chebval(x, coef), atol=1e-12)
        np.testing.assert_allclose(out[3], C.chebval(x, C.chebder(coef)) / half, atol=1e-11)
        np.testing.assert_allclose(out[1], F[0] + half * C.chebval(x, C.chebint(coef, lbnd=-1)), atol=1e-12)
        np.testing.assert_allclose(out[2], Phi[0] + F[0] * (T - a)
                                   + half**2 * C.chebval(x, C.chebint(coef, m=2, lbnd=-1)), atol=1e-12)


def _smooth(t):
    return np.column_stack([np.sin(0.3 * t) + 2.0, np.exp(-0.05 * t), 1.0 / (1.0 + 0.01 * t * t)])


def test_forcing_integrals_match_quadrature_across_a_jump():
    # f smooth on [0, 4] and on [4, 20], jumping at 4 (a gust switch): one piece each.
    jump = np.array([0.5, -0.3, 0.2])
    pieces = [(0.0, 4.0, 12), (4.0, 20.0, 24)]
    t = np.concatenate([_piece(a, b, n) for a, b, n in pieces])
    f = _smooth(t)
    f[13:] += jump

    def exact_f(s, i):
        return _smooth(np.array([s]))[0, i] + (jump[i] if s >= 4.0 else 0.0)

    forcing = spectral_forcing(t, f)
    for T in (1.3, 4.0, 9.7, 20.0):
        fT, FT, PhiT = (x[0] for x in forcing.at(np.array([T])))
        for i in range(3):
            F_q = quad(exact_f, 0.0, T, args=(i,), points=[4.0], epsabs=1e-13, epsrel=1e-13, limit=200)[0]
            Phi_q = quad(lambda s, i=i, T=T: (T - s) * exact_f(s, i), 0.0, T, points=[4.0], epsabs=1e-13,
                         epsrel=1e-13, limit=200)[0]
            assert FT[i] == pytest.approx(F_q, abs=1e-11)
            assert PhiT[i] == pytest.approx(Phi_q, abs=1e-10)
            if T != 4.0:
                assert fT[i] == pytest.approx(exact_f(T, i), abs=1e-11)


def test_past_the_last_node_the_polynomial_goes_on_one_spacing_then_is_held():
    t = _piece(0.0, 10.0, 8)
    f = _smooth(t)
    forcing = spectral_forcing(t, f)
    reach = pieces.reach(t)
    assert reach - 10.0 == pytest.approx(t[-1] - t[-2])
    inside = 10.0 + 0.5 * (reach - 10.0)
    # Up to the reach: the interpolant itself, continued.
    np.testing.assert_allclose(forcing.at(np.array([inside]))[0][0], C.chebval(inside / 5.0 - 1.0, forcing.m),
                               atol=1e-13)
    # Beyond the reach f is held: F grows linearly, Phi quadratically, continuously.
    f_r, F_r, Phi_r = (x[0] for x in forcing.at(np.array([reach])))
    f_b, F_b, Phi_b = (x[0] for x in forcing.at(np.array([reach + 2.0])))
    np.testing.assert_allclose(f_b, f_r, atol=1e-14)
    np.testing.assert_allclose(F_b, F_r + 2.0 * f_r, atol=1e-12)
    np.testing.assert_allclose(Phi_b, Phi_r + 2.0 * F_r + 2.0 * f_r, atol=1e-11)


def test_nested_error_estimate_vanishes_for_low_degree_and_tracks_the_half_rule_error():
    n, a, b = 16, 0.0, 40.0
    t = _piece(a, b, n)
    F, Phi, coef = np.zeros((n + 1, 3)), np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    low = np.column_stack([t**3, t**5 / 1e4, 1.0 + 0 * t])  # degree <= n/2: both rules exact
    assert max(cheb.segment_integrate(t, low, 0, n, cheb.tables(), F, Phi, coef, np.empty((3, n + 1)))) < 1e-9
    smooth = _smooth(t)
    e_F, _ = cheb.segment_integrate(t, smooth, 0, n, cheb.tables(), F, Phi, coef, np.empty((3, n + 1)))
    half = _piece(a, b, n // 2)
    F_half, Phi_half = np.zeros((n // 2 + 1, 3)), np.zeros((n // 2 + 1, 3))
    cheb.segment_integrate(half, _smooth(half), 0, n // 2, cheb.tables(), F_half, Phi_half,
                           np.zeros((n // 2 + 1, 3)), np.empty((3, n + 1)))
    exact = [quad(lambda s, i=i: _smooth(np.array([s]))[0, i], a, b, epsabs=1e-13)[0] for i in range(3)]
    half_error = np.max(np.abs(F_half[-1] - exact))
    full_error = np.max(np.abs(F[-1] - exact))
    assert e_F == pytest.approx(half_error, rel=1e-3)  # the estimate is the half rule's error
    assert full_error < 1e-3 * e_F  # and the full rule is far better


def test_node_count_grows_with_length_and_when_refined_stays_even_and_is_capped():
    assert pieces.node_count(1e-4, 0) == 1
    counts = [pieces.node_count(L, 0) for L in (0.5, 2.0, 10.0, 40.0)]
    assert counts == sorted(counts) and all(c % 2 == 0 for c in counts)
    refined = [pieces.node_count(10.0, r) for r in range(4)]
    assert all(c % 2 == 0 for c in refined)  # the nested error estimate needs even degrees
    for low, high in zip(refined, refined[1:], strict=False):
        assert high >= pieces.REFINE_GROWTH * low
    coarse = [pieces.node_count(L, -1) for L in (0.5, 10.0, 40.0)]  # the first iterations' grid
    assert all(c % 2 == 0 and c >= 2 for c in coarse)
    assert all(c <= pieces.node_count(L, 0) // 2 + 1 for c, L in zip(coarse, (0.5, 10.0, 40.0), strict=True))
    assert pieces.node_count(10.0, 9) == cheb.MAX_NODES


def test_pieces_meet_at_doubled_nodes_with_the_gust_before_and_after():
    gusts = GustProfile([0.3, 2.0, 7.5, 20.0], [[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]])
    t0 = 0.1
    nodes, rows, seg_start, seg_n = pieces.spectral_nodes(10.0, gusts.t, t0, np.zeros(5, dtype=np.int64))
    assert nodes[0] == 0.0 and nodes[-1] == 10.0 and np.all(np.diff(nodes) >= 0)
    assert seg_n.size == 4  # switches at 0.2, 1.9, 7.4 inside (0, 10)
    for j, s in enumerate(gusts.t[:3]):
        end = seg_start[j] + seg_n[j]
        assert nodes[end] == nodes[end + 1] == pytest.approx(s - t0, abs=1e-14)
        assert rows[end] == j and rows[end + 1] == j + 1
    np.testing.assert_array_equal(pieces.runs(nodes)[0], seg_start)


def test_spectral_forcing_is_not_made_from_arbitrary_samples():
    with pytest.raises(ValueError, match="spectral"):
        Forcing.from_samples(np.linspace(0, 1, 5), np.zeros((5, 3)), "spectral")
    with pytest.raises(ValueError, match="switch"):
        PlanOptions(integration="spectral", switch_nodes=False)


def test_a_shifted_forcing_is_the_same_piecewise_polynomial():
    t = np.concatenate([_piece(0.0, 4.0, 10), _piece(4.0, 20.0, 20)])
    forcing = spectral_forcing(t, _smooth(t))
    for shift in (1.7, 4.0, 15.0):
        nodes, values = pieces.shifted_samples(forcing.t, forcing.m, shift)
        moved = spectral_forcing(nodes, values)
        s = np.linspace(0.0, 20.0 - shift, 37)
        np.testing.assert_allclose(moved.at(s)[0], forcing.at(s + shift)[0], atol=1e-12)


@pytest.mark.parametrize("wind_model", ["airspeed", "push"])
@pytest.mark.parametrize("scenario", ["none", "uni", "any"])
def test_spectral_plans_agree_with_the_cubic_and_land_within_a_micrometre(scenario, wind_model):
    env = Environment(gusts=generate_gusts(scenario, seed=5), wind_model=wind_model)
    spectral = plan_landing(R0, V0, RF, VF, env, SPECTRAL)
    cubic = plan_landing(R0, V0, RF, VF, env, CUBIC)
    assert spectral.status == STATUS_CONVERGED, spectral.message
    assert spectral.forcing.t.size < 0.25 * cubic.forcing.t.size
    # The cubic method's own error is O(h^4) ~ 1e-7 relative in T.
    assert spectral.T == pytest.approx(cubic.T, rel=1e-7)
    np.testing.assert_allclose(spectral.a0, cubic.a0, atol=1e-6 * np.abs(cubic.a0).max())
    ev = evaluate_plan(spectral, RF, VF, env)
    assert ev.eps_r < 1e-6 and ev.eps_v < 1e-6
    # An independent flight of the true dynamics (scipy DOP853 at rtol 1e-12) agrees.
    y_T, _ = simulate(spectral.control, spectral.T, R0, V0, env)
    independent = errors_at_end(y_T, RF, VF)
    assert independent.eps_r < 1e-6 and independent.eps_v < 1e-6
    # The plan's own model lands exactly where it aims.
    r, v = spectral.predicted_state(spectral.T)
    assert np.linalg.norm(r[0] - RF) < 1e-8 and np.linalg.norm(v[0] - VF) < 1e-9


def test_spectral_warm_start_agrees_with_a_cold_start_in_fewer_iterations():
    env = Environment(gusts=generate_gusts("any", 9))
    plan = plan_landing(R0, V0, RF, VF, env, SPECTRAL)
    t_now = 12.0
    r_now, v_now = plan.predicted_state(t_now)
    cold = plan_landing(r_now[0], v_now[0], RF, VF, env, SPECTRAL, t0=t_now)
    warm = plan_landing(r_now[0], v_now[0], RF, VF, env, SPECTRAL, t0=t_now, warm_start=plan)
    assert warm.success and cold.success
    assert warm.iterations < cold.iterations
    assert warm.T == pytest.approx(cold.T, rel=1e-9)
    assert warm.T == pytest.approx(plan.T - t_now, rel=1e-6)


@pytest.mark.parametrize("options", [SPECTRAL, CUBIC, PlanOptions.paper(N=10, M=200)],
                         ids=["spectral", "cubic", "paper"])
def test_batched_plans_equal_separate_plans(options):
    rng = np.random.default_rng(11)
    r0s = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000], (6, 3))
    v0s = rng.uniform([-100, -100, -500], [100, 100, -300], (6, 3))
    envs = [Environment(gusts=generate_gusts(s, seed=k)) for k, s in enumerate(["none", "uni", "any"] * 2)]
    r0s[4] = [0.0, 0.0, 60_000.0]  # above the ISA model: this case fails
    v0s[4] = [0.0, 0.0, 300.0]
    batch = plan_landings(r0s, v0s, RF, VF, envs, options)
    assert len(batch) == 6
    for k in range(6):
        alone = plan_landing(r0s[k], v0s[k], RF, VF, envs[k], options)
        assert batch.status[k] == alone.status and batch.messages[k] == alone.message
        assert batch.iterations[k] == alone.iterations
        np.testing.assert_array_equal([batch.T[k], batch.cost[k]], [alone.T, alone.cost])
        np.testing.assert_array_equal(np.stack([batch.a0[k], batch.a1[k]]), np.stack([alone.a0, alone.a1]))
    assert batch.status[4] == STATUS_FAILED and not batch.success[4] and np.isnan(batch.T[4])
    assert np.all(batch.compute_s > 0)


def test_batch_input_shapes_are_checked():
    with pytest.raises(ValueError, match="environments"):
        plan_landings(np.zeros((3, 3)), np.zeros((3, 3)), RF, VF, [Environment()] * 2)


def test_anderson_step_solves_a_linear_fixed_point_in_a_few_maps():
    # g(x) = M x + c with M diagonal of three distinct eigenvalues: the residuals span
    # three directions, so the type-II step with DEPTH >= 4 lands on the fixed point
    # after a few maps (as GMRES would), where the plain iteration (|-0.9|^n) needs hundreds.
    from mavguide.guidance.planning import _anderson

    rng = np.random.default_rng(4)
    eig = np.array([-0.9, 0.5, 0.2])[rng.integers(0, 3, (40, 3))]
    c = rng.normal(size=(40, 3))
    fixed = c / (1.0 - eig)
    x = np.zeros((40, 3))
    memory = _anderson.anderson_memory(40)
    for _ in range(_anderson.DEPTH + 1):
        x = _anderson.anderson_step(memory, x, eig * x + c)
    np.testing.assert_allclose(x, fixed, rtol=1e-9, atol=1e-9)
    plain = np.zeros((40, 3))
    for _ in range(_anderson.DEPTH + 1):
        plain = eig * plain + c
    assert np.abs(plain - fixed).max() > 0.1


def test_spectral_plans_reach_the_cubic_plans_in_fewer_iterations():
    # The accelerated fixed point is the same fixed point (T within 1e-7: both methods
    # integrate to ~1e-8 here), reached in at least a quarter fewer iterations over gusty cases.
    rng = np.random.default_rng(21)
    spectral_its, cubic_its = [], []
    for k in range(6):
        r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000])
        v0 = rng.uniform([-100, -100, -500], [100, 100, -300])
        env = Environment(gusts=generate_gusts(("uni", "any")[k % 2], seed=k))
        spectral = plan_landing(r0, v0, RF, VF, env, SPECTRAL)
        cubic = plan_landing(r0, v0, RF, VF, env, CUBIC)
        assert spectral.status == cubic.status == STATUS_CONVERGED
        assert spectral.T == pytest.approx(cubic.T, rel=1e-7)
        spectral_its.append(spectral.iterations)
        cubic_its.append(cubic.iterations)
    assert np.mean(spectral_its) <= 0.75 * np.mean(cubic_its)


def test_a_plans_forcing_carries_every_pieces_coefficients():
    # The iterations compute only the last piece's coefficients; the plan's forcing
    # must still be the complete piecewise polynomial of its samples.
    env = Environment(gusts=generate_gusts("any", seed=4))
    plan = plan_landing(R0, V0, RF, VF, env, SPECTRAL)
    assert plan.success and np.count_nonzero(np.diff(plan.forcing.t) == 0.0) >= 1
    full = spectral_forcing(plan.forcing.t, plan.forcing.f)
    np.testing.assert_allclose(plan.forcing.m, full.m, rtol=0.0, atol=1e-14)


def test_the_zero_of_h_sought_above_a_floor_gives_up_below_it():
    env = Environment(gusts=generate_gusts("any", seed=4))
    plan = plan_landing(R0, V0, RF, VF, env, SPECTRAL)
    args = (R0, V0, RF, VF, *plan.forcing.arrays)
    T, found = _kernels.solve_time(*args, 0.7 * plan.T, 1e-13, 50)
    assert found and T == pytest.approx(plan.T, rel=1e-9)
    T2, found2, inside = _kernels.solve_time_above(*args, 0.7 * plan.T, 1e-13, 50, -np.inf)
    assert (T2, found2, inside) == (T, found, True)
    assert _kernels.solve_time_above(*args, 0.85 * plan.T, 1e-13, 50, 0.8 * plan.T)[1:] == (True, True)
    assert not _kernels.solve_time_above(*args, 0.99 * plan.T, 1e-13, 50, 1.01 * plan.T)[2]


def test_the_trajectory_on_a_rebuilt_grid_reads_kept_pieces_off_their_integrals():
    # A rebuild for a new T keeps every piece but the last: there the new nodes are the
    # old ones, and the integrals at them are taken as they are; in the last piece they
    # come from its polynomial. Both agree with the polynomial evaluated everywhere.
    env = Environment(gusts=generate_gusts("uni", seed=4))
    plan = plan_landing([300.0, -200.0, 9000.0], [20.0, 10.0, -400.0], RF, VF, env, SPECTRAL)
    t, f, F, Phi, m, method = plan.forcing.arrays
    refine = np.zeros(env.gusts.w.shape[0], dtype=np.int64)
    nodes, _, seg_start, seg_n = pieces.spectral_nodes(plan.T * 1.001, env.gusts.t, 0.0, refine)
    kept = seg_start[-1]
    np.testing.assert_array_equal(nodes[:kept], t[:kept])
    F_at, Phi_at = pieces.integrals_at_sorted(t, f, F, Phi, m, nodes)
    np.testing.assert_array_equal(F_at[:kept], F[:kept])
    np.testing.assert_array_equal(Phi_at[:kept], Phi[:kept])
    out = np.empty((4, 3))
    for j in range(nodes.size):  # the polynomial, one time at a time
        _kernels.forcing_at_time(t, f, F, Phi, m, _kernels.SPECTRAL, nodes[j], out)
        np.testing.assert_allclose(F_at[j], out[1], rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(Phi_at[j], out[2], rtol=1e-12, atol=1e-9)


def test_the_iterations_integrals_are_the_full_ones_where_they_are_used():
    # During the iterations Phi inside a piece is formed for the altitude only (the
    # samples depend on the position through it alone) and the coefficients for the last
    # piece only; F everywhere, Phi at every piece's end, and the last piece's
    # coefficients are those of the full integration.
    t = np.concatenate([_piece(0.0, 4.0, 8), _piece(4.0, 20.0, 14), _piece(20.0, 31.0, 10)])
    f = _smooth(t)
    seg_start, seg_n = pieces.runs(t)
    F, Phi, coef, e_F, e_Phi = pieces.spectral_integrate(t, f, seg_start, seg_n, cheb.tables())
    F2, Phi2, coef2, e_F2, e_Phi2 = pieces.spectral_integrate_from(t, f, seg_start, seg_n, cheb.tables(), 2, True)
    np.testing.assert_array_equal(F2, F)
    np.testing.assert_array_equal(Phi2[:, 2], Phi[:, 2])
    ends = seg_start + seg_n
    np.testing.assert_array_equal(Phi2[ends], Phi[ends])
    assert np.all(Phi2[1:seg_n[0], :2] == 0.0)  # not formed
    np.testing.assert_array_equal(coef2[seg_start[2]:], coef[seg_start[2]:])
    np.testing.assert_array_equal(e_F2, e_F)
    np.testing.assert_array_equal(e_Phi2, e_Phi)
