"""The compiled kernels agree with the readable numpy models they mirror."""
import numpy as np

from mavguide.guidance.planning import _kernels as k
from mavguide.model.gusts import GustProfile, generate_gusts
from mavguide.model.physics import perturbation, physics_params
from mavguide.model.vehicle import FALCON9


def test_kernel_perturbation_equals_the_physics_model():
    rng = np.random.default_rng(3)
    r = rng.uniform([-1000, -1000, 0], [1000, 1000, 10000], (200, 3))
    v = rng.uniform(-400, 400, (200, 3))
    gusts = generate_gusts("any", 5)
    rows = rng.integers(0, gusts.w.shape[0], 200)
    fast = k.perturbation_at_nodes(r, v, gusts.w, rows, physics_params(FALCON9))
    np.testing.assert_allclose(fast, perturbation(r, v, gusts.w[rows]), rtol=1e-13, atol=1e-15)


def test_nodes_double_every_switch_with_the_gust_before_and_after():
    gusts = GustProfile([0.3, 2.0, 7.5, 20.0], [[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]])
    t0 = 0.1  # plan starts later than the gust clock: switches at 0.2, 1.9, 7.4 (20 is beyond)
    nodes, rows = k.build_nodes(10.0, 11, True, gusts.t, t0)
    assert nodes.size == 11 + 2 * 3
    assert np.all(np.diff(nodes) >= 0)
    for j, s in enumerate(gusts.t[:3]):
        idx = np.flatnonzero(np.isclose(nodes, s - t0, rtol=0, atol=1e-12))
        assert idx.size == 2 and rows[idx[0]] == j and rows[idx[1]] == j + 1
    # Uniform nodes take the gust in force at their scenario time.
    at_switch = [i for s in gusts.t[:3] for i in np.flatnonzero(np.isclose(nodes, s - t0, atol=1e-12))]
    uniform = ~np.isin(np.arange(nodes.size), at_switch)
    np.testing.assert_array_equal(rows[uniform], gusts.index(t0 + nodes[uniform]))
    plain, _ = k.build_nodes(10.0, 11, False, gusts.t, t0)
    np.testing.assert_allclose(plain, np.linspace(0, 10, 11))


def test_compiled_autonomous_time_is_the_numpy_one():
    from mavguide.guidance.planning import _plan
    from mavguide.guidance.planning.linear import autonomous_time

    rng = np.random.default_rng(8)
    rf, vf = np.zeros(3), np.array([0.0, 0.0, -0.1])
    for _ in range(50):
        r0 = rng.uniform([-1000, -1000, 100], [1000, 1000, 10000])
        v0 = rng.uniform([-100, -100, -500], [100, 100, 50])
        f = rng.uniform([-1, -1, -11], [1, 1, -8])
        T, found = _plan.autonomous_time(r0, v0, rf, vf, f)
        assert found
        assert T == autonomous_time(r0, v0, rf, vf, f) or abs(T / autonomous_time(r0, v0, rf, vf, f) - 1) < 1e-13
    # f = 0 and a target reached ever more cheaply by waiting: no positive root, as the numpy one says.
    T, found = _plan.autonomous_time(np.array([0, 0, 100.0]), np.zeros(3), rf, np.zeros(3), np.zeros(3))
    assert not found


def test_positive_roots_are_numpys_positive_real_roots():
    # The compiled first step's root finder (brackets between the derivatives' roots)
    # against the companion-matrix roots of np.roots, on random polynomials of degree
    # 1-4 with coefficients over six decades.
    from mavguide.guidance.planning import _plan

    rng = np.random.default_rng(3)
    for _ in range(3000):
        degree = rng.integers(1, 5)
        p = np.zeros(5)
        p[4 - degree:] = rng.normal(size=degree + 1) * 10.0 ** rng.uniform(-3, 3, size=degree + 1)
        roots, count = _plan.positive_roots(p)
        expected = np.roots(np.trim_zeros(p, "f"))
        expected = np.sort(expected[(np.abs(expected.imag) <= 1e-6 * np.abs(expected)) & (expected.real > 0)].real)
        assert count == expected.size
        np.testing.assert_allclose(roots[:count], expected, rtol=1e-10)


def test_positive_roots_find_a_double_root_and_none_of_a_monomial():
    from mavguide.guidance.planning import _plan

    roots, count = _plan.positive_roots(np.poly([2.5, 2.5, -1.0, 7.0]))  # touches zero at 2.5
    assert count >= 2
    assert np.abs(roots[:count] - 2.5).min() < 1e-7 and np.abs(roots[:count] - 7.0).min() < 1e-12
    assert _plan.positive_roots(np.array([0.0, 0.0, 3.0, 0.0, 0.0]))[1] == 0
    assert _plan.positive_roots(np.zeros(5))[1] == 0
