"""Whole plans of Algorithm 1 in one compiled call: the first step, and many cases at once.

Private to :mod:`mavguide.guidance.algorithm1` and :mod:`mavguide.guidance.batch`. The
first step is the autonomous solution with the constant ``f(t0, r0, v0)``: the least-cost
positive root of the quartic of :func:`mavguide.guidance.linear.autonomous_quartic` (the
eigenvalues of its companion matrix, as ``np.roots``, then two Newton steps on the
quartic, as :func:`~mavguide.guidance.linear.autonomous_time`), then
:func:`mavguide.guidance._kernels.iterate`.
"""
from __future__ import annotations

import time

import numba
import numpy as np

from mavguide.guidance import _kernels as _k
from mavguide.guidance import _pieces
from mavguide.model.jit import jit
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
    lead = 0
    while lead < 5 and p[lead] == 0.0:
        lead += 1
    last = 4
    while last > lead and p[last] == 0.0:
        last -= 1  # trailing zeros are roots at 0, never positive
    degree = last - lead
    if degree < 1:
        return np.nan, False
    companion = np.zeros((degree, degree), dtype=np.complex128)
    for j in range(degree):
        companion[0, j] = -p[lead + 1 + j] / p[lead]
    for j in range(1, degree):
        companion[j, j - 1] = 1.0
    roots = np.linalg.eigvals(companion)
    scale = 1.0
    for z in roots:
        scale = max(scale, abs(z))
    best_T, best_J = np.nan, np.inf
    for z in roots:
        if abs(z.imag) > 1e-9 * scale or not z.real > 0.0:
            continue
        T = _polish(p, z.real)
        F_T = f * T
        Phi_T = 0.5 * f * T * T
        a0, a1 = _k.coefficients_at(T, r0, v0, rf, vf, F_T, Phi_T)
        J = _k.cost(T, a0, a1)
        if J < best_J:
            best_T, best_J = T, J
    return best_T, np.isfinite(best_T)


@jit
def _polish(p, T):
    """Two Newton steps on the quartic ``p`` (highest power first)."""
    for _ in range(2):
        q = 0.0
        dq = 0.0
        for c in p:
            dq = dq * T + q
            q = q * T + c
        step = q / dq
        if np.isfinite(step):
            T -= step
    return T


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
    """First step then :func:`~mavguide.guidance._kernels.iterate`: ``iterate``'s result."""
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
            T, found = _k.solve_time(r0, v0, rf, vf, ft, ff, fF, fPhi, fm, fmethod, T_guess, 1e-13, 50)
            if found and T > 0.0:
                vals = np.empty((4, 3))
                _k.forcing_at_time(ft, ff, fF, fPhi, fm, fmethod, T, vals)
                a = np.empty((2, 3))
                a[0], a[1] = _k.coefficients_at(T, r0, v0, rf, vf, vals[1], vals[2])
                return _k.iterate(bc, t0, T, a, forcing, options, gusts, phys, tables)
    return plan_cold(bc, t0, options, gusts, phys, tables)


@jit
def _clock():
    with numba.objmode(now="float64"):
        now = time.perf_counter()
    return now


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
        begin = _clock()
        gusts = (gust_t[gust_t_start[k]:gust_t_start[k + 1]], gust_w[gust_w_start[k]:gust_w_start[k + 1]])
        code, T_k, a_k, history, _ = plan_cold(bcs[k], t0s[k], options, gusts, phys[k], tables)
        status[k], T[k], iterations[k] = code, T_k, history.shape[1]
        a[k] = a_k
        elapsed[k] = _clock() - begin
    return status, T, a, iterations, elapsed
