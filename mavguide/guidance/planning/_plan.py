"""Whole plans of Algorithm 1 in one compiled call: the first step, and many cases at once.

Private to :mod:`mavguide.guidance.planning.algorithm1` and :mod:`mavguide.guidance.planning.batch`. The
first step is the autonomous solution with the constant ``f(t0, r0, v0)``: the least-cost
positive root of the quartic of :func:`mavguide.guidance.planning.linear.autonomous_quartic` (:func:`positive_roots`;
:func:`~mavguide.guidance.planning.linear.autonomous_time` is the numpy form, by ``np.roots``), then
:func:`mavguide.guidance.planning._kernels.iterate`.
"""
from __future__ import annotations

import numpy as np

from mavguide.guidance.planning import _chebyshev as _cheb
from mavguide.guidance.planning import _kernels as _k
from mavguide.guidance.planning import _pieces
from mavguide.model.jit import jit, perf_counter
from mavguide.model.perturbation import perturbation

# Status codes of the first step, beyond the kernel's (mapped to messages by algorithm1).
K_NO_AUTONOMOUS_TIME = 5  # the quartic has no positive real root
K_NON_FINITE_START = 6  # a boundary condition or f(t0, r0, v0) is not finite


@jit
def autonomous_time(r0, v0, rf, vf, f):
    """``(T, found)``: the least-cost positive root of the autonomous quartic."""
    dr = r0 - rf
    p = np.array([np.dot(f, f), 0.0, -4.0 * (np.dot(v0, v0) + np.dot(v0, vf) + np.dot(vf, vf)),
                  -24.0 * np.dot(dr, v0 + vf), -36.0 * np.dot(dr, dr)])
    roots, count = positive_roots(p)
    best_T, best_J = np.nan, np.inf
    for j in range(count):
        T = roots[j]
        a0, a1 = _k.coefficients_at(T, r0, v0, rf, vf, f * T, 0.5 * f * T * T)
        J = _k.cost(T, a0, a1)
        if J < best_J:
            best_T, best_J = T, J
    return best_T, np.isfinite(best_T)


@jit
def positive_roots(p):
    """The positive real roots of the polynomial ``p`` (highest power first, degree <= 4), increasing.

    Returns ``(roots, count)``. Between two consecutive positive roots of ``p'``
    (and 0, and Fujiwara's bound on the roots) ``p`` is monotone, so each root is
    bracketed by a sign change; the roots of ``p'`` come the same way from ``p''``,
    down to a linear derivative. A root where ``p`` only touches zero (a double
    root) is a root of ``p'`` with ``p`` zero to round-off there. Replaces a
    companion matrix's eigenvalues (a LAPACK call, most of the first step's time).
    """
    lead = 0
    while lead < p.size and p[lead] == 0.0:
        lead += 1
    degree = p.size - 1 - lead
    roots = np.empty(4)
    if degree < 1:
        return roots, 0
    q = p[lead:] / p[lead]  # monic
    bound = 0.0  # Fujiwara's bound on the roots' moduli: far tighter than Cauchy's for these scales
    for i in range(1, degree + 1):
        bound = max(bound, (abs(q[i]) * (0.5 if i == degree else 1.0)) ** (1.0 / i))
    bound = 2.01 * bound  # the bound can be met (degree 1): a margin keeps the brackets open
    if not bound > 0.0:
        return roots, 0  # p = c x^n: no positive root
    # derivatives[d] holds the d-th derivative's coefficients (highest first) in its first degree + 1 - d.
    derivatives = np.zeros((degree, degree + 1))
    derivatives[0, :] = q
    for d in range(1, degree):
        m = degree - d + 1  # degree of the one before
        for j in range(m):
            derivatives[d, j] = derivatives[d - 1, j] * (m - j)
    count = 0
    top = derivatives[degree - 1]  # linear: its root in closed form
    r = -top[1] / top[0]
    if 0.0 < r < bound:
        roots[0] = r
        count = 1
    for d in range(degree - 2, -1, -1):
        coeffs = derivatives[d, :degree + 1 - d]
        count = _roots_between(coeffs, roots, count, bound, d == 0)
    return roots, count


@jit
def _horner(c, x):
    value = 0.0
    slope = 0.0
    for a in c:
        slope = slope * x + value
        value = value * x + a
    return value, slope


@jit
def _roots_between(c, roots, count, bound, touching):
    """The roots of ``c`` in ``(0, bound)`` from its derivative's there (``roots[:count]``),
    written back into ``roots``, increasing; with ``touching``, also where ``c`` only
    touches zero (zero to round-off at a root of the derivative, no sign change)."""
    edges = np.empty(count + 2)
    edges[0] = 0.0
    edges[1:count + 1] = roots[:count]
    edges[count + 1] = bound
    values = np.empty(count + 2)
    for j in range(count + 2):
        values[j], _ = _horner(c, edges[j])
    found = 0
    for j in range(count + 1):
        lo, hi = edges[j], edges[j + 1]
        if j > 0 and touching and (values[j - 1] < 0.0) == (values[j + 1] < 0.0):
            size = 0.0
            for a in c:
                size = size * abs(lo) + abs(a)
            if abs(values[j]) <= 1e-12 * size and found < roots.size:
                roots[found] = lo
                found += 1
        # At most roots.size: a double root near round-off can show as touching and crossing both.
        if lo < hi and (values[j] < 0.0 < values[j + 1] or values[j + 1] < 0.0 < values[j]) and found < roots.size:
            roots[found] = _bracketed_root(c, lo, hi, values[j])
            found += 1
    return found


@jit
def _bracketed_root(c, lo, hi, v_lo):
    """The root of ``c`` in ``[lo, hi]`` where it changes sign: Newton, kept in the bracket by bisection."""
    x = 0.5 * (lo + hi)
    for _ in range(200):
        v, dv = _horner(c, x)
        if v == 0.0:
            return x
        if (v < 0.0) == (v_lo < 0.0):
            lo = x
        else:
            hi = x
        step = v / dv if dv != 0.0 else np.inf
        x_new = x - step
        if not lo < x_new < hi:
            x_new = 0.5 * (lo + hi)
        if abs(x_new - x) <= 1e-14 * abs(x) or hi - lo <= 1e-15 * hi:  # quadratic: at round-off after it
            return x_new
        x = x_new
    return x


@jit
def first_step(bc, t0, gusts, phys):
    """``(status, T, a, f0)`` of the autonomous first step; status -1 when it succeeded."""
    r0, v0, rf, vf = bc[0], bc[1], bc[2], bc[3]
    gust_t, gust_w = gusts
    row = np.searchsorted(gust_t, t0, side="right")
    f0 = np.empty(3)
    f0[0], f0[1], f0[2] = perturbation(r0[2], v0[0], v0[1], v0[2], gust_w[row, 0], gust_w[row, 1], phys)
    a = np.zeros((2, 3))
    if not (np.all(np.isfinite(bc)) and np.all(np.isfinite(f0))):
        return K_NON_FINITE_START, np.nan, a, f0
    T, found = autonomous_time(r0, v0, rf, vf, f0)
    if not found:
        return K_NO_AUTONOMOUS_TIME, np.nan, a, f0
    a0, a1 = _k.coefficients_at(T, r0, v0, rf, vf, f0 * T, 0.5 * f0 * T * T)
    a[0] = a0
    a[1] = a1
    return -1, T, a, f0


@jit
def constant_forcing(f0):
    """The forcing tuple of a constant ``f0`` (one node; the autonomous problem)."""
    f = np.empty((1, 3))
    f[0] = f0
    return np.zeros(1), f, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), _k.CUBIC


@jit
def plan_cold(bc, t0, options, gusts, phys, tables):
    """First step then :func:`~mavguide.guidance.planning._kernels.iterate`: ``iterate``'s result."""
    status, T, a, f0 = first_step(bc, t0, gusts, phys)
    if status >= 0:
        history = np.full((2, 0), np.nan)
        return status, T, a, history, constant_forcing(f0)
    return _k.iterate(bc, t0, T, a, constant_forcing(f0), options, gusts, phys, tables)


@jit
def shift_forcing(forcing, shift, tables):
    """The forcing from plan time ``shift`` on, re-based to 0 (same method).

    Spectral: each piece resampled on its own degree's nodes (exact). Otherwise the
    samples after ``shift`` with the value at ``shift`` in front, integrated again.
    """
    t, f, F, Phi, m, method = forcing
    if method == _k.SPECTRAL:
        nodes, values = _pieces.shifted_samples(t, m, shift)
        if nodes.size > 1:
            seg_start, seg_n = _pieces.runs(nodes)
            F2, Phi2, coef, _, _ = _pieces.spectral_integrate(nodes, values, seg_start, seg_n, tables)
            return nodes, values, F2, Phi2, coef, method
    vals = np.empty((4, 3))
    _k.forcing_at_time(t, f, F, Phi, m, method, shift, vals)
    if method == _k.SPECTRAL:
        return constant_forcing(vals[0])
    keep = np.flatnonzero(t > shift)
    nodes = np.empty(keep.size + 1)
    values = np.empty((keep.size + 1, 3))
    nodes[0] = 0.0
    values[0] = vals[0]
    for j in range(keep.size):
        nodes[j + 1] = t[keep[j]] - shift
        values[j + 1] = f[keep[j]]
    if nodes.size == 1:
        return constant_forcing(vals[0])
    slopes = _k.node_slopes(nodes, values) if method == _k.CUBIC else np.zeros_like(values)
    F2, Phi2 = _k.integrate(nodes, values, slopes, method)
    return nodes, values, F2, Phi2, slopes, method


@jit
def plan_warm(bc, t0, options, gusts, phys, tables, warm_forcing, warm_t0, warm_T):
    """A replan at ``t0`` from a previous plan (its forcing, start time and ``T``).

    Its forcing shifted to ``t0`` and its remaining time seed the iterations (the
    zero of ``H`` near the remaining time replaces the autonomous first step); if
    that finds no positive time, this is :func:`plan_cold`.
    """
    shift = t0 - warm_t0
    T_guess = warm_T - shift
    if T_guess > 0.0:
        forcing = shift_forcing(warm_forcing, shift, tables)
        r0, v0, rf, vf = bc[0], bc[1], bc[2], bc[3]
        ft, ff, fF, fPhi, fm, fmethod = forcing
        if np.all(np.isfinite(ff)):
            piece = _k.last_piece(ft, fm, fmethod, np.empty((3, 3, _cheb.MAX_NODES + 5)))
            T, found, _ = _k.solve_time_near(r0, v0, rf, vf, ft, ff, fF, fPhi, fm, fmethod, T_guess, 1e-13, 50,
                                             -np.inf, piece)
            if found and T > 0.0:
                vals = np.empty((4, 3))
                _k.forcing_at_time(ft, ff, fF, fPhi, fm, fmethod, T, vals)
                a = np.empty((2, 3))
                a[0], a[1] = _k.coefficients_at(T, r0, v0, rf, vf, vals[1], vals[2])
                return _k.iterate(bc, t0, T, a, forcing, options, gusts, phys, tables)
    return plan_cold(bc, t0, options, gusts, phys, tables)


@jit
def plan_many(bcs, t0s, options, gust_t, gust_t_start, gust_w, gust_w_start, phys, tables):
    """:func:`plan_cold` for each case ``k``, in one call.

    Case ``k``'s boundary conditions ``bcs[k]`` (4, 3), start time ``t0s[k]``, gust
    switch times ``gust_t[gust_t_start[k]:gust_t_start[k + 1]]`` and values (rows of
    ``gust_w`` likewise), packed physics ``phys[k]``. Returns per case the status,
    ``T``, ``a`` (K, 2, 3), the iterations and the wall time of its solve.
    """
    K = bcs.shape[0]
    status = np.empty(K, dtype=np.int64)
    T = np.empty(K)
    a = np.empty((K, 2, 3))
    iterations = np.empty(K, dtype=np.int64)
    elapsed = np.empty(K)
    for k in range(K):
        begin = perf_counter()
        gusts = (gust_t[gust_t_start[k]:gust_t_start[k + 1]], gust_w[gust_w_start[k]:gust_w_start[k + 1]])
        code, T_k, a_k, history, _ = plan_cold(bcs[k], t0s[k], options, gusts, phys[k], tables)
        status[k], T[k], iterations[k] = code, T_k, history.shape[1]
        a[k] = a_k
        elapsed[k] = perf_counter() - begin
    return status, T, a, iterations, elapsed
