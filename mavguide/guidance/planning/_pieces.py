"""The piecewise Chebyshev forcing of the spectral method: pieces between gust switches, compiled.

Private to the guidance kernels (:mod:`mavguide.guidance.planning._kernels`). A spectral
forcing is a run of segments (:mod:`mavguide.guidance.planning._chebyshev`), one per piece
of ``[0, T]`` between gust switches, meeting at doubled nodes; its node array holds
every segment's Chebyshev-Lobatto nodes, its ``m`` rows the coefficients. This module
chooses the pieces and their degrees, integrates and evaluates the whole run, and
shifts it for warm starts (``docs/derivations.md``, "Spectral integration between gust switches").
"""
from __future__ import annotations

import numpy as np

from mavguide.guidance.planning._chebyshev import (
    MAX_NODES,
    gather_samples,
    segment_coefficients,
    segment_integrals,
    segment_nodes,
    segment_series,
    series_at,
    series_value,
)
from mavguide.model.jit import jit

#: Node count of a piece of length ``L`` (s) before any refinement, ``min(3.75 sqrt(L), 7.5 + L / 4)``
#: rounded up to even (the nested estimate needs it): 4 for a 0.6 s piece, 10 for 6 s, 20 for 45 s.
#: Chosen on the bench's landings (``tools/bench_plan.py``): starting a little below what the error
#: estimate settles on and growing by :data:`REFINE_GROWTH` where it asks for more spends fewer
#: nodes than starting at it and doubling (a node costs about its degree: the matrices are dense).
NODES_PER_ROOT_SECOND = 3.75
LONG_PIECE_NODES = 7.5
LONG_PIECE_SECONDS_PER_NODE = 4.0
#: Below this length (s) a segment is one linear piece: its integral is below round-off.
TINY_SEGMENT = 1e-3
#: A segment's node count grows by :data:`REFINE_GROWTH` while the nested-rule estimate of ``F(b)``
#: exceeds ``TOL_F`` (m/s) or that of ``Phi(b)`` exceeds ``TOL_PHI`` (m). The estimate is the
#: error of the half rule; the full rule's is about its square over the scale of ``Phi``.
TOL_F = 2e-6
TOL_PHI = 2e-5
#: Growth of a segment's degree at each refinement (rounded up to even).
REFINE_GROWTH = 1.5


@jit
def node_count(length, refine):
    """Degree of a segment of ``length`` seconds refined ``refine`` times (``refine < 0``: the
    coarse first grid, half the degree); at most :data:`MAX_NODES`, the largest the tables hold,
    whatever the length (a long or non-finite one is capped before it becomes an integer)."""
    if length < TINY_SEGMENT:
        return 1
    raw = min(NODES_PER_ROOT_SECOND * np.sqrt(length), LONG_PIECE_NODES + length / LONG_PIECE_SECONDS_PER_NODE)
    if not raw < 2 * MAX_NODES:  # the coarse grid halves it: no degree below the cap is lost
        raw = 2 * MAX_NODES
    n = max(int(np.ceil(0.5 * raw)) * 2, 2)
    if refine < 0:
        n = max(int(np.ceil(0.25 * n)) * 2, 2)
    for _ in range(refine):
        if n >= MAX_NODES:
            break
        n = int(np.ceil(0.5 * REFINE_GROWTH * n)) * 2
    return min(n, MAX_NODES)


@jit
def spectral_nodes(t_end, gust_t, t0, refine):
    """Chebyshev-Lobatto nodes on each piece of ``[0, t_end]`` between gust switches.

    Returns ``nodes``, the gust row of each node (piece ``j`` lies in row ``lo + j``,
    so the doubled node at a switch carries the rows before and after it), and each
    piece's first node and degree. ``refine[row]`` doublings apply to the piece in ``row``.
    """
    lo = np.searchsorted(gust_t, t0, side="right")
    hi = np.searchsorted(gust_t, t0 + t_end, side="left")
    pieces = hi - lo + 1
    edges = np.empty(pieces + 1)
    edges[0] = 0.0
    for j in range(lo, hi):
        edges[j - lo + 1] = gust_t[j] - t0
    edges[pieces] = t_end
    seg_n = np.empty(pieces, dtype=np.int64)
    seg_start = np.empty(pieces, dtype=np.int64)
    total = 0
    for j in range(pieces):
        seg_n[j] = node_count(edges[j + 1] - edges[j], refine[lo + j])
        seg_start[j] = total
        total += seg_n[j] + 1
    nodes = np.empty(total)
    rows = np.empty(total, dtype=np.int64)
    for j in range(pieces):
        segment_nodes(edges[j], edges[j + 1], seg_n[j], nodes, seg_start[j])
        rows[seg_start[j]:seg_start[j] + seg_n[j] + 1] = lo + j
    return nodes, rows, seg_start, seg_n


@jit
def spectral_integrate(t, f, seg_start, seg_n, tables):
    """``F``, ``Phi`` and the coefficients of every piece, and the worst error estimates.

    Returns ``(F, Phi, coef, err_F, err_Phi)``; ``err_*[j]`` is piece ``j``'s estimate.
    """
    return spectral_integrate_from(t, f, seg_start, seg_n, tables, 0, False)


@jit
def spectral_integrate_from(t, f, seg_start, seg_n, tables, coef_from, altitude_only):
    """:func:`spectral_integrate` with the coefficients of pieces ``coef_from`` on only
    (the earlier rows of ``coef`` are zero: :func:`fill_coefficients` writes them) and,
    with ``altitude_only``, ``Phi`` of the horizontal axes at the pieces' ends only (zero
    inside; :func:`~mavguide.guidance.planning._chebyshev.segment_integrals`)."""
    K = t.size
    F = np.zeros((K, 3))
    Phi = np.zeros((K, 3))
    coef = np.zeros((K, 3))
    pieces = seg_n.size
    err_F = np.zeros(pieces)
    err_Phi = np.zeros(pieces)
    g = np.empty((3, MAX_NODES + 1))
    for j in range(pieces):
        s = seg_start[j]
        if j > 0:
            F[s] = F[s - 1]
            Phi[s] = Phi[s - 1]
        err_F[j], err_Phi[j] = segment_integrals(t, f, s, seg_n[j], tables, F, Phi, g, altitude_only)
        if j >= coef_from:
            segment_coefficients(f, s, seg_n[j], tables, coef, g)
    return F, Phi, coef, err_F, err_Phi


@jit
def fill_coefficients(f, seg_start, seg_n, tables, coef, upto):
    """The coefficients of pieces ``0..upto - 1`` into ``coef`` (see :func:`spectral_integrate_from`)."""
    g = np.empty((3, MAX_NODES + 1))
    for j in range(upto):
        gather_samples(f, seg_start[j], seg_n[j], g)
        segment_coefficients(f, seg_start[j], seg_n[j], tables, coef, g)


@jit
def runs(t):
    """First node and degree of each run of strictly increasing nodes (the pieces)."""
    K = t.size
    count = 1
    for k in range(1, K):
        if not t[k] > t[k - 1]:
            count += 1
    seg_start = np.empty(count, dtype=np.int64)
    seg_n = np.empty(count, dtype=np.int64)
    j = 0
    seg_start[0] = 0
    for k in range(1, K):
        if not t[k] > t[k - 1]:
            seg_n[j] = k - 1 - seg_start[j]
            j += 1
            seg_start[j] = k
    seg_n[j] = K - 1 - seg_start[j]
    return seg_start, seg_n


@jit
def piece_of(t, k):
    """First node and degree of the run holding the segment ``[t[k], t[k + 1]]``."""
    start = k
    while start > 0 and t[start - 1] < t[start]:
        start -= 1
    end = k + 1
    while end + 1 < t.size and t[end + 1] > t[end]:
        end += 1
    return start, end - start


@jit
def shifted_samples(t, coef, shift):
    """Nodes and samples of the same piecewise polynomial from time ``shift`` on, re-based to 0.

    Each piece that ends after ``shift`` keeps its degree; the first is cut at
    ``shift`` (a cut piece shorter than :data:`TINY_SEGMENT` is dropped and the
    next one starts at 0, an extrapolation over less than that). A polynomial
    resampled on its own degree's nodes is the same polynomial, so the shift is exact.
    Returns empty arrays if no piece ends after ``shift``.
    """
    seg_start, seg_n = runs(t)
    keep = 0
    for j in range(seg_n.size):
        if t[seg_start[j] + seg_n[j]] - shift >= TINY_SEGMENT and seg_n[j] > 0:
            keep += seg_n[j] + 1
    nodes = np.empty(keep)
    values = np.empty((keep, 3))
    out = 0
    C = np.empty((3, 3, MAX_NODES + 5))
    for j in range(seg_n.size):
        s, n = seg_start[j], seg_n[j]
        a, b = t[s], t[s + n]
        if b - shift < TINY_SEGMENT or n == 0:
            continue
        new_a = 0.0 if out == 0 else max(a - shift, 0.0)
        segment_nodes(new_a, b - shift, n, nodes, out)
        segment_series(coef, s, n, C)
        half = 0.5 * (b - a)
        for k in range(n + 1):
            series_value(C, n, (nodes[out + k] + shift - a) / half - 1.0, values, out + k)
        out += n + 1
    return nodes, values


@jit
def reach(t):
    """How far past the last node the last piece's polynomial is used: one end spacing.

    A degree-``n`` Chebyshev series continued by ``d`` past ``x = 1`` grows by up to
    ``T_n(1 + d)``; one end spacing, ``d = 1 - cos(pi / n)``, bounds it by ``cosh(pi) ~ 12``
    whatever ``n``, so the polynomial's tail errors are not amplified past that.
    """
    last = t.size - 1
    return t[last] + (t[last] - t[last - 1])


@jit
def extended_at(t, F, Phi, coef, start, n, T, out):
    """:func:`segment_at`, past the last node continued by the polynomial up to
    :func:`reach`, and beyond that by the value held there."""
    C = np.empty((3, 3, n + 5))
    segment_series(coef, start, n, C)
    extended_series_at(t, F, Phi, C, start, n, T, out)


@jit
def extended_series_at(t, F, Phi, C, start, n, T, out):
    """:func:`extended_at` from the piece's :func:`~mavguide.guidance.planning._chebyshev.segment_series` ``C``."""
    reach_end = reach(t) if start + n == t.size - 1 else np.inf
    Te = min(T, reach_end)
    series_at(t, F, Phi, C, start, n, Te, out)
    if T > Te:
        d = T - Te
        for i in range(3):
            out[2, i] += d * (out[1, i] + 0.5 * d * out[0, i])
            out[1, i] += d * out[0, i]
            out[3, i] = 0.0


@jit
def integrals_at_sorted(t, f, F, Phi, coef, times):
    """``F`` and ``Phi`` at increasing ``times`` (n, 3 each): each piece's series formed
    once (:func:`~mavguide.guidance.planning._chebyshev.segment_series`), then one shared pass
    per time (the trajectory on new nodes).

    A time that is one of the nodes takes ``F`` and ``Phi`` there as they are: when
    new nodes are built for a new ``T``, only the last piece's have moved.
    """
    q = times.size
    F_out = np.empty((q, 3))
    Phi_out = np.empty((q, 3))
    last = t.size - 1
    C = np.empty((3, 3, MAX_NODES + 5))
    vals = np.empty((4, 3))
    start = n = -1  # the piece whose series is in C
    k = 0
    for j in range(q):
        T = times[j]
        while k < last and t[k + 1] <= T:  # both sorted: the last node at or before T
            k += 1
        if T == t[k]:
            for i in range(3):
                F_out[j, i] = F[k, i]
                Phi_out[j, i] = Phi[k, i]
            continue
        if k == last and (last == 0 or not t[last] > t[last - 1]):  # past a lone or doubled last node: held
            d = T - t[last]
            for i in range(3):
                F_out[j, i] = F[last, i] + d * f[last, i]
                Phi_out[j, i] = Phi[last, i] + d * (F[last, i] + 0.5 * d * f[last, i])
            continue
        segment = min(k, last - 1)
        if not start <= segment < start + n:
            start, n = piece_of(t, segment)
            segment_series(coef, start, n, C)
        extended_series_at(t, F, Phi, C, start, n, T, vals)  # past the last node: continued, then held
        for i in range(3):
            F_out[j, i] = vals[1, i]
            Phi_out[j, i] = vals[2, i]
    return F_out, Phi_out
