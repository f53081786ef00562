"""Compiled kernels of Algorithm 1 (numba), plain numbers in and out.

Why compiled: an iteration is ~50 small-array operations, whose numpy per-call
overhead (~5 us each) would dominate. Everything here is private:
:mod:`mavguide.guidance.planning.linear` and :mod:`mavguide.guidance.planning.algorithm1` wrap it.

Conventions: a forcing is five arrays ``(t, f, F, Phi, m)`` (nodes, samples,
cumulative integrals and, for the cubic method, the slopes ``df/dt`` at the
nodes) plus an integration ``method`` code (``Forcing.arrays``, passed splatted
or, to :func:`iterate`, as one tuple); vectors are ``float64`` arrays of shape
``(3,)``; ``(K, 3)`` arrays hold one row per node. The physics is the one
compiled :func:`mavguide.model.perturbation.perturbation` with its packed
constants ``phys`` (:func:`mavguide.model.physics.physics_params`); the numba
settings are those of :mod:`mavguide.model.jit`.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from mavguide.guidance.planning import _chebyshev as _cheb
from mavguide.guidance.planning import _pieces
from mavguide.guidance.planning._anderson import anderson_memory, anderson_step
from mavguide.guidance.planning._nodal import (  # noqa: F401 (the method codes are the kernels' API too)
    CUBIC,
    LINEAR,
    METHOD_CODES,
    RECTANGLE,
    SPECTRAL,
    TRAPEZOID,
    build_nodes,
    hermite_at,
    integrate,
    node_slopes,
)
from mavguide.model.jit import jit
from mavguide.model.perturbation import perturbation

#: Settings of :func:`iterate`: iteration count ``N``, uniform nodes ``M``, stopping
#: tolerance ``tol`` (<= 0: none), integration ``method`` code, ``switch_nodes`` flag.
IterateOptions = namedtuple("IterateOptions", "N M tol method switch_nodes")

# Kernel status codes (mapped to Plan.status / messages by algorithm1).
K_CONVERGED, K_ITERATION_LIMIT, K_NO_ROOT, K_NON_FINITE_F, K_DIVERGED = 0, 1, 2, 3, 4


@jit
def forcing_at_time(t, f, F, Phi, m, method, T, out):
    """Write ``f, F, Phi, df/dt`` at time ``T`` into the rows of ``out`` (4, 3).

    Between nodes ``f`` is the Chebyshev interpolant of the piece (spectral,
    coefficients in ``m``; past the last node its polynomial goes on for one end
    spacing, then its value is held), the Hermite cubic (cubic method), the linear
    interpolant (linear, trapezoid) or constant (rectangle); it is held constant
    past the last node. At a doubled node the segment right of the jump is used.
    """
    last = t.size - 1
    k = np.searchsorted(t, T, side="right") - 1
    k = min(max(k, 0), last)
    s = T - t[k]
    h = t[k + 1] - t[k] if k < last else 0.0
    if method == SPECTRAL and (h > 0.0 or (k == last and last > 0 and t[last] > t[last - 1])):
        start, n = _pieces.piece_of(t, min(k, last - 1))
        _pieces.extended_at(t, F, Phi, m, start, n, T, out)
        return
    if method == CUBIC and h > 0.0:
        hermite_at(f, F, Phi, m, k, h, s, out)
        return
    for i in range(3):
        slope = 0.0
        if method != RECTANGLE and h > 0.0:
            slope = (f[k + 1, i] - f[k, i]) / h
        out[0, i] = f[k, i] + slope * s
        out[1, i] = F[k, i] + s * (f[k, i] + 0.5 * slope * s)
        if method == TRAPEZOID:
            # The rule's own Phi, so it is continuous at the nodes (the trapezoid on F).
            out[2, i] = Phi[k, i] + 0.5 * s * (F[k, i] + out[1, i])
        else:
            out[2, i] = Phi[k, i] + s * (F[k, i] + s * (0.5 * f[k, i] + slope * s / 6.0))
        out[3, i] = slope


@jit
def forcing_at(t, f, F, Phi, m, method, times):
    """``f, F, Phi`` at many times: three ``(n, 3)`` arrays."""
    n = times.size
    f_out = np.empty((n, 3))
    F_out = np.empty((n, 3))
    Phi_out = np.empty((n, 3))
    vals = np.empty((4, 3))
    for j in range(n):
        forcing_at_time(t, f, F, Phi, m, method, times[j], vals)
        f_out[j] = vals[0]
        F_out[j] = vals[1]
        Phi_out[j] = vals[2]
    return f_out, F_out, Phi_out


@jit
def coefficients_at(T, r0, v0, rf, vf, F_T, Phi_T):
    """``(a0, a1)`` meeting the final conditions at ``T`` (linear.coefficients)."""
    a0 = np.empty(3)
    a1 = np.empty(3)
    for i in range(3):
        Bv = v0[i] - vf[i] + F_T[i]
        Br = r0[i] - rf[i] + v0[i] * T + Phi_T[i]
        a0[i] = 6.0 * Br / T**2 - 2.0 * Bv / T
        a1[i] = 6.0 * Bv / T**2 - 12.0 * Br / T**3
    return a0, a1


@jit
def cost(T, a0, a1):
    """Energy cost ``1/2 int_0^T |a0 + a1 t|^2 dt`` (:func:`mavguide.guidance.planning.linear.cost`), compiled."""
    J = 0.0
    for i in range(3):
        J += a0[i] * a0[i] * T + a0[i] * a1[i] * T * T + a1[i] * a1[i] * T**3 / 3.0
    return 0.5 * J


@jit
def hamiltonian_and_slope(T, r0, v0, rf, vf, t, f, F, Phi, m, method):
    """``H(T)`` of the free final time and its exact derivative ``dH/dT``."""
    vals = np.empty((4, 3))
    forcing_at_time(t, f, F, Phi, m, method, T, vals)
    return _hamiltonian(T, r0, v0, rf, vf, vals)


@jit
def _hamiltonian(T, r0, v0, rf, vf, vals):
    """``H(T)`` and ``dH/dT`` from the forcing's ``f, F, Phi, df/dt`` at ``T`` (rows of ``vals``)."""
    H = 0.0
    dH = 0.0
    i1 = 1.0 / T  # one division: the powers of 1/T by multiplication
    i2 = i1 * i1
    i3 = i2 * i1
    i4 = i2 * i2
    for i in range(3):
        f_T, F_T, Phi_T, slope = vals[0, i], vals[1, i], vals[2, i], vals[3, i]
        Bv = v0[i] - vf[i] + F_T
        Br = r0[i] - rf[i] + v0[i] * T + Phi_T
        a0 = 6.0 * Br * i2 - 2.0 * Bv * i1
        a1 = 6.0 * Bv * i2 - 12.0 * Br * i3
        dBv = f_T  # d/dT of v0 - vf + F(T)
        dBr = v0[i] + F_T  # d/dT of r0 - rf + v0 T + Phi(T)
        da0 = 6.0 * dBr * i2 - 12.0 * Br * i3 - 2.0 * dBv * i1 + 2.0 * Bv * i2
        da1 = 6.0 * dBv * i2 - 12.0 * Bv * i3 - 12.0 * dBr * i3 + 36.0 * Br * i4
        lam = a0 + a1 * T
        dlam = da0 + da1 * T + a1
        H += -0.5 * lam * lam - a1 * vf[i] + lam * f_T
        dH += -lam * dlam - da1 * vf[i] + dlam * f_T + lam * slope
    return H, dH


#: The last spectral piece's series (:func:`mavguide.guidance.planning._chebyshev.segment_series`): the
#: zero of ``H`` is sought there, and the series is formed once per iteration, not per evaluation.
#: ``start`` -1: none (every evaluation goes through :func:`forcing_at_time`).
LastPiece = namedtuple("LastPiece", "start n series")


@jit
def _no_last_piece():
    return LastPiece(-1, 0, np.empty((3, 3, 0)))


@jit
def last_piece(t, m, method, series):
    """The :data:`LastPiece` of a spectral forcing ``(t, m)``, its series written into
    ``series`` (3, 3, at least the degree + 5); none for the other methods."""
    if method != SPECTRAL or t.size < 2 or not t[-1] > t[-2]:
        return _no_last_piece()
    start, n = _pieces.piece_of(t, t.size - 2)
    _cheb.segment_series(m, start, n, series)
    return LastPiece(start, n, series)


@jit
def _forcing_value(t, f, F, Phi, m, method, T, out, last):
    """:func:`forcing_at_time`, from ``last``'s series in its piece."""
    if last.start >= 0 and T >= t[last.start]:
        _pieces.extended_series_at(t, F, Phi, last.series, last.start, last.n, T, out)
    else:
        forcing_at_time(t, f, F, Phi, m, method, T, out)


@jit
def solve_time(r0, v0, rf, vf, t, f, F, Phi, m, method, T_guess, rtol, max_steps):
    """Zero of ``H(T)`` near ``T_guess``: Newton, steps capped at 20 % of ``T``,
    bisection once a sign change is bracketed (a jump of ``f`` makes ``H`` jump)."""
    T, found, _ = solve_time_above(r0, v0, rf, vf, t, f, F, Phi, m, method, T_guess, rtol, max_steps, -np.inf)
    return T, found


@jit
def solve_time_above(r0, v0, rf, vf, t, f, F, Phi, m, method, T_guess, rtol, max_steps, T_floor):
    """:func:`solve_time` that gives up (``inside`` False) as soon as ``H`` is wanted
    below ``T_floor``, or the zero lies there: ``(T, found, inside)``."""
    return solve_time_near(r0, v0, rf, vf, t, f, F, Phi, m, method, T_guess, rtol, max_steps, T_floor,
                           _no_last_piece())


@jit
def solve_time_near(r0, v0, rf, vf, t, f, F, Phi, m, method, T_guess, rtol, max_steps, T_floor, last):
    """:func:`solve_time_above`, evaluating ``H`` in the :data:`LastPiece` ``last`` from its series."""
    T, below, above = T_guess, np.nan, np.nan  # the latest T with H < 0, and with H > 0
    vals = np.empty((4, 3))
    for _ in range(max_steps):
        if T < T_floor:
            return T, False, False
        _forcing_value(t, f, F, Phi, m, method, T, vals, last)
        H, dH = _hamiltonian(T, r0, v0, rf, vf, vals)
        if H == 0.0:
            return T, True, True
        if H < 0.0:
            below = T
        else:
            above = T
        step = -H / dH if dH != 0.0 and np.isfinite(dH) else np.inf
        step = min(max(step, -0.2 * T), 0.2 * T)
        T_new = T + step
        if not (np.isnan(below) or np.isnan(above)):
            lo, hi = min(below, above), max(below, above)
            if not (lo < T_new < hi):
                T_new = 0.5 * (lo + hi)
        if abs(T_new - T) <= rtol * T:
            return T_new, True, T_new >= T_floor
        T = T_new
    return T, False, True


@jit
def perturbation_at_nodes(r, v, gust_w, rows, phys):
    """The paper's ``f = a_d + a_w + a_g`` at each node, node ``k`` in gust row ``rows[k]``."""
    n = r.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        j = rows[k]
        out[k, 0], out[k, 1], out[k, 2] = perturbation(r[k, 2], v[k, 0], v[k, 1], v[k, 2],
                                                       gust_w[j, 0], gust_w[j, 1], phys)
    return out


@jit
def trajectory_at_nodes(t, r0, v0, a0, a1, F, Phi):
    """``r, v`` of the linear solution at the nodes of its own forcing."""
    K = t.size
    r = np.empty((K, 3))
    v = np.empty((K, 3))
    for k in range(K):
        tk = t[k]
        for i in range(3):
            v[k, i] = v0[i] + F[k, i] - tk * (a0[i] + 0.5 * a1[i] * tk)
            r[k, i] = r0[i] + v0[i] * tk + Phi[k, i] - tk * tk * (0.5 * a0[i] + a1[i] * tk / 6.0)
    return r, v


@jit
def trajectory_at(times, r0, v0, a0, a1, t, f, F, Phi, m, method):
    """``r, v`` of the linear solution at arbitrary times (interpolating the forcing)."""
    if method == SPECTRAL and _is_sorted(times):
        F_at, Phi_at = _pieces.integrals_at_sorted(t, f, F, Phi, m, times)
    else:
        _, F_at, Phi_at = forcing_at(t, f, F, Phi, m, method, times)
    return trajectory_at_nodes(times, r0, v0, a0, a1, F_at, Phi_at)


@jit
def _all_finite(x):
    for v in x.flat:
        if not np.isfinite(v):
            return False
    return True


@jit
def _is_sorted(x):
    for k in range(1, x.size):
        if x[k] < x[k - 1]:
            return False
    return True


@jit
def _relative_change(T, a0, a1, T_new, a0_new, a1_new):
    d0 = 0.0
    d1 = 0.0
    n0 = 0.0
    n1 = 0.0
    for i in range(3):
        d0 += (a0_new[i] - a0[i]) ** 2
        d1 += (a1_new[i] - a1[i]) ** 2
        n0 += a0_new[i] ** 2
        n1 += a1_new[i] ** 2
    scale = np.sqrt(n0) + np.sqrt(n1) * T_new
    control_change = (np.sqrt(d0) + np.sqrt(d1) * T_new) / scale
    return max(abs(T_new - T) / T_new, control_change)


@jit
def iterate(bc, t0, T, a, forcing, options, gusts, phys, tables):
    """Iterations 2..N of Algorithm 1 from the solution ``(T, a)`` with ``forcing``.

    Parameters: ``bc`` (4, 3) rows ``r0, v0, rf, vf``; ``t0`` the scenario time of
    plan time 0; ``a`` (2, 3) rows ``a0, a1``; ``forcing`` the tuple
    ``(t, f, F, Phi, m, method)``; ``options`` an :data:`IterateOptions`;
    ``gusts`` the tuple ``(switch times, values)``; ``phys`` the packed physics;
    ``tables`` the spectral matrices (:func:`mavguide.guidance.planning._chebyshev.tables`).

    Nodes are rebuilt only when ``T`` leaves the last node spacing (spectral: also
    when a piece needs more nodes); on unchanged nodes the previous trajectory is read off the integrals
    directly (no interpolation) and, spectral, the new samples are mixed with the previous
    ones by Anderson acceleration (:mod:`mavguide.guidance.planning._anderson`).

    Returns ``(status, T, a, history, forcing)``: the last solution, ``history``
    (2, iterations) holding ``T`` and the relative change after each iteration,
    and the forcing of the last linear solution.
    """
    r0, v0, rf, vf = bc[0], bc[1], bc[2], bc[3]
    a0, a1 = a[0].copy(), a[1].copy()
    N, tol, method = max(options.N, 1), options.tol, options.method
    gust_t, gust_w = gusts
    ft, ff, fF, fPhi, fm, fmethod = forcing
    history = np.empty((2, N))
    history[0, 0] = T
    history[1, 0] = np.inf
    n = 1
    status = K_ITERATION_LIMIT
    grid = NodeGrid(np.empty(0), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64),
                    np.empty(0, dtype=np.int64), 0.0, 0.0)
    refine = np.zeros(gust_w.shape[0], dtype=np.int64)
    coarse_rows = np.full(gust_w.shape[0], -1, dtype=np.int64)
    # Cold starts (from the autonomous step) on half the degrees while the plan moves by more than
    # COARSE_UNTIL; a warm start (a spectral forcing) is close already.
    coarse = method == SPECTRAL and fmethod != SPECTRAL
    grid_coarse = False
    pending = False  # a spectral piece asked for more nodes
    memory = anderson_memory(0)
    partial = False  # only the last piece's coefficients are in fm
    series = np.empty((3, 3, _cheb.MAX_NODES + 5))
    vals = np.empty((4, 3))
    while n < N:
        rebuilt = grid.nodes.size == 0 or pending or not (grid.lo <= T <= grid.hi) or (grid_coarse and not coarse)
        kept = KEPT_ALL
        if rebuilt:
            old = grid
            grid = _grid(T, options, gust_t, t0, coarse_rows if coarse else refine)
            grid_coarse = coarse
            kept = _kept_pieces(old.seg_n, grid.seg_n)
            if partial and kept == KEPT_NONE:
                partial = _complete(old, ff, fm, tables)
            # On kept pieces the new nodes are the old ones: the trajectory is read off there.
            r, v = trajectory_at(grid.nodes, r0, v0, a0, a1, ft, ff, fF, fPhi, fm, fmethod)
        else:
            r, v = trajectory_at_nodes(grid.nodes, r0, v0, a0, a1, fF, fPhi)
        nodes = grid.nodes
        f = perturbation_at_nodes(r, v, gust_w, grid.rows, phys)
        if not _all_finite(f):
            status = K_NON_FINITE_F
            break
        if method == SPECTRAL:
            if kept != KEPT_ALL:
                memory = anderson_memory(nodes.size)
            else:
                # Kept degrees: the last piece's nodes moved with T, by less than a node spacing,
                # so the samples still stand for the same functions and the memory serves.
                f = anderson_step(memory, ff, f)
            # Only the last piece's coefficients: H is evaluated near T, in that piece
            # (the others' are filled in when a zero is sought or the nodes move elsewhere).
            last = grid.seg_n.size - 1
            # And Phi inside the pieces of the altitude alone: the next samples need no more (the
            # returned forcing is integrated in full at the end).
            F, Phi, m, err_F, err_Phi = _pieces.spectral_integrate_from(nodes, f, grid.seg_start, grid.seg_n,
                                                                      tables, last, True)
            partial = last > 0
            pending = not grid_coarse and _refine(grid, err_F, err_Phi, refine)
        else:
            m = node_slopes(nodes, f) if method == CUBIC else np.zeros_like(f)
            F, Phi = integrate(nodes, f, m, method)
        ft, ff, fF, fPhi, fm, fmethod = nodes, f, F, Phi, m, method
        T_floor = nodes[grid.seg_start[grid.seg_n.size - 1]] if partial else -np.inf
        piece = last_piece(ft, fm, fmethod, series)
        T_new, found, inside = solve_time_near(r0, v0, rf, vf, ft, ff, fF, fPhi, fm, fmethod, T, 1e-13, 50,
                                               T_floor, piece)
        if not inside:
            partial = _complete(grid, ff, fm, tables)
            T_new, found = solve_time(r0, v0, rf, vf, ft, ff, fF, fPhi, fm, fmethod, T, 1e-13, 50)
        if not (found and T_new > 0.0):
            status = K_NO_ROOT
            break
        _forcing_value(ft, ff, fF, fPhi, fm, fmethod, T_new, vals, piece)
        a0_new, a1_new = coefficients_at(T_new, r0, v0, rf, vf, vals[1], vals[2])
        change = _relative_change(T, a0, a1, T_new, a0_new, a1_new)
        T, a0, a1 = T_new, a0_new, a1_new
        history[0, n] = T
        history[1, n] = change
        n += 1
        if not np.isfinite(change):
            status = K_DIVERGED
            break
        coarse = coarse and change > COARSE_UNTIL
        if tol > 0.0 and change <= tol and not pending and not grid_coarse:
            status = K_CONVERGED
            break
    if fmethod == SPECTRAL:  # every piece's coefficients, and Phi of every axis
        seg_start, seg_n = _pieces.runs(ft)
        fF, fPhi, fm, _, _ = _pieces.spectral_integrate(ft, ff, seg_start, seg_n, tables)
    a_out = np.empty((2, 3))
    a_out[0] = a0
    a_out[1] = a1
    return status, T, a_out, history[:, :n].copy(), (ft, ff, fF, fPhi, fm, fmethod)


#: The nodes of an iteration: times, gust rows, the spectral pieces (first node,
#: degree; empty for the other methods) and the range ``[lo, hi]`` of ``T`` they serve.
NodeGrid = namedtuple("NodeGrid", "nodes rows seg_start seg_n lo hi")


@jit
def _grid(T, options, gust_t, t0, refine):
    """Nodes for a final time near ``T``: spectral pieces, or ``M`` uniform nodes (and switches)."""
    if options.method == SPECTRAL:
        # The pieces end at T, and serve while T stays within one end spacing of it (the
        # last polynomial is continued that far): the flight past the target, where the
        # speed can pass through zero, is never sampled. Up to the next switch only. A switch
        # within that spacing gets a piece of the same length after it: H jumps there, and a zero
        # of H on the jump (T at the switch) is seen from both sides, not from the gust before.
        nodes, rows, seg_start, seg_n = _pieces.spectral_nodes(T, gust_t, t0, refine)
        spacing = _pieces.reach(nodes) - T
        following = np.searchsorted(gust_t, t0 + T, side="left")
        if following < gust_t.size and gust_t[following] - t0 < T + spacing:
            t_end = gust_t[following] - t0 + spacing
            following += 1
            if following < gust_t.size:
                t_end = min(t_end, gust_t[following] - t0)
            nodes, rows, seg_start, seg_n = _pieces.spectral_nodes(t_end, gust_t, t0, refine)
        hi = _pieces.reach(nodes)
        if following < gust_t.size:
            hi = min(hi, gust_t[following] - t0)
        return NodeGrid(nodes, rows, seg_start, seg_n, T - spacing, hi)
    M = options.M
    t_end = T * (1.0 + 0.5 / (M - 1))
    nodes, rows = build_nodes(t_end, M, options.switch_nodes, gust_t, t0)
    empty = np.empty(0, dtype=np.int64)
    return NodeGrid(nodes, rows, empty, empty, t_end - t_end / (M - 1), t_end)


#: Relative change of the plan below which the spectral iterations leave their coarse first grid.
COARSE_UNTIL = 1e-2


#: What a rebuild kept of the previous pieces (:func:`_kept_pieces`).
KEPT_NONE, KEPT_ALL_BUT_LAST, KEPT_ALL = 0, 1, 2


@jit
def _kept_pieces(old_n, new_n):
    """The pieces' degrees before and after a rebuild: all the same, all but the last, or not."""
    if old_n.size != new_n.size or old_n.size == 0:
        return KEPT_NONE
    for j in range(old_n.size - 1):
        if old_n[j] != new_n[j]:
            return KEPT_NONE
    return KEPT_ALL if old_n[-1] == new_n[-1] else KEPT_ALL_BUT_LAST


@jit
def _complete(grid, f, coef, tables):
    """Fill in the coefficients of all but the last piece; False (no longer partial)."""
    _pieces.fill_coefficients(f, grid.seg_start, grid.seg_n, tables, coef, grid.seg_n.size - 1)
    return False


@jit
def _refine(grid, err_F, err_Phi, refine):
    """Double the nodes of every piece whose error estimate is above tolerance; True if any."""
    more = False
    for j in range(grid.seg_n.size):
        if (err_F[j] > _pieces.TOL_F or err_Phi[j] > _pieces.TOL_PHI) and grid.seg_n[j] < _cheb.MAX_NODES:
            refine[grid.rows[grid.seg_start[j]]] += 1
            more = True
    return more
