"""Chebyshev (Clenshaw-Curtis) integration of a forcing on smooth segments, compiled.

Private to the guidance kernels (:mod:`mavguide.guidance._kernels`). A segment
``[a, b]`` of a spectral forcing holds ``n + 1`` Chebyshev-Lobatto nodes
``t_k = a + (b - a) (x_k + 1) / 2``, ``x_k = -cos(k pi / n)`` (increasing, both
ends included), so segments meet at doubled nodes like the other methods' jumps.
On it ``f`` is the degree-``n`` interpolant ``p(x) = sum_j c_j T_j(x)`` of the
samples; ``F`` and ``Phi`` at the nodes are its exact first and second integrals
(integration matrices), and the coefficients ``c_j`` sit in the forcing's ``m``
rows of the segment, so ``f, f', F, Phi`` at any time are exact for ``p`` too
(``docs/derivations.md``, "Spectral integration between gust switches").

The matrices for every ``n`` up to :data:`MAX_NODES` are built once with numpy
(:func:`build_tables`) and handed to the kernels as one flat array and offsets.
"""
from __future__ import annotations

from collections import namedtuple
from functools import cache

import numpy as np
from numpy.polynomial import chebyshev as _cheb

from mavguide.model.jit import jit

#: Largest polynomial degree of a segment.
MAX_NODES = 64

#: ``offsets[n]`` is where the block of degree ``n`` starts in ``data``: the
#: values-to-coefficients matrix ``D``, the integration matrices ``S1``, ``S2``
#: (each ``(n + 1)^2``, row-major) and the error rows ``E1``, ``E2`` (``n + 1``).
Tables = namedtuple("Tables", "offsets data")


def lobatto_points(n: int) -> np.ndarray:
    """``x_k = -cos(k pi / n)``, ``k = 0..n``: increasing, ``-1`` and ``1`` exact."""
    x = -np.cos(np.pi * np.arange(n + 1) / n)
    x[0], x[-1] = -1.0, 1.0
    if n % 2 == 0:
        x[n // 2] = 0.0
    return x


def coefficient_matrix(n: int) -> np.ndarray:
    """``D`` with ``c = D f``: Chebyshev coefficients of the interpolant of samples at the points."""
    k = np.arange(n + 1)
    gamma = np.where((k == 0) | (k == n), 2.0, 1.0)
    # T_j(x_k) = cos(j (pi - k pi / n)) = (-1)^j cos(j k pi / n)
    T = (-1.0) ** k[:, None] * np.cos(np.pi * np.outer(k, k) / n)
    return 2.0 / n * T / gamma[:, None] / gamma[None, :]


def integration_matrices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``S1, S2``: ``(S1 f)_k = int_{-1}^{x_k} p``, ``(S2 f)_k = int_{-1}^{x_k} (x_k - s) p(s) ds``."""
    x = lobatto_points(n)
    D = coefficient_matrix(n)
    S1 = _cheb.chebval(x, _cheb.chebint(D, m=1, lbnd=-1.0)).T
    S2 = _cheb.chebval(x, _cheb.chebint(D, m=2, lbnd=-1.0)).T
    return S1, S2


@cache
def tables() -> Tables:
    """:func:`build_tables` of :data:`MAX_NODES`, built on first use (~0.1 s) and kept."""
    return build_tables(MAX_NODES)


def build_tables(max_nodes: int = MAX_NODES) -> Tables:
    """The matrices of every degree ``1..max_nodes`` in one flat array (see :data:`Tables`).

    ``E1 . f`` and ``E2 . f`` are the differences between the degree-``n`` rule and the
    nested degree-``n/2`` rule (every other node) for ``F`` and ``Phi`` at the segment's
    end: the error estimate that decides the node count (zero rows for odd ``n``).
    """
    blocks, offsets, at = [], np.zeros(max_nodes + 1, dtype=np.int64), 0
    ends = {}
    for n in range(1, max_nodes + 1):
        S1, S2 = integration_matrices(n)
        ends[n] = (S1[-1], S2[-1])
        E1, E2 = np.zeros(n + 1), np.zeros(n + 1)
        if n % 2 == 0:
            E1[::2], E2[::2] = ends[n // 2]
            E1, E2 = S1[-1] - E1, S2[-1] - E2
        block = np.concatenate([coefficient_matrix(n).ravel(), S1.ravel(), S2.ravel(), E1, E2])
        offsets[n] = at
        blocks.append(block)
        at += block.size
    return Tables(offsets, np.concatenate(blocks))


@jit
def segment_nodes(a, b, n, out, start):
    """Write the ``n + 1`` nodes of ``[a, b]`` into ``out[start:start + n + 1]``."""
    half = 0.5 * (b - a)
    for k in range(n + 1):
        out[start + k] = a + half * (1.0 - np.cos(np.pi * k / n))
    out[start] = a
    out[start + n] = b


@jit
def segment_integrate(t, f, start, n, tables, F, Phi, coef, g):
    """Integrals and coefficients on the segment of nodes ``start..start + n``.

    ``F[start]`` and ``Phi[start]`` hold the values at ``a`` (continuity across the
    previous segment); this writes ``F``, ``Phi`` at the other nodes and the
    coefficients into ``coef[start:start + n + 1]``. Returns the nested-rule error
    estimates of ``F(b)`` and ``Phi(b)`` (largest axis). ``g`` is scratch space, at
    least (3, n + 1): the samples axis by axis, so the dot products are contiguous and vectorise.
    """
    errors = segment_integrals(t, f, start, n, tables, F, Phi, g)
    segment_coefficients(f, start, n, tables, coef, g)
    return errors


@jit
def _gather(f, start, n, g):
    for j in range(n + 1):
        for i in range(3):
            g[i, j] = f[start + j, i]


@jit
def segment_integrals(t, f, start, n, tables, F, Phi, g):
    """:func:`segment_integrate` without the coefficients (the iterations need them only
    where ``H`` is evaluated); ``g`` holds the samples axis by axis afterwards."""
    offsets, data = tables
    size = (n + 1) * (n + 1)
    base = offsets[n]
    half = 0.5 * (t[start + n] - t[start])
    a = t[start]
    _gather(f, start, n, g)
    S1 = data[base + size:base + 2 * size].reshape((n + 1, n + 1))
    S2 = data[base + 2 * size:base + 3 * size].reshape((n + 1, n + 1))
    for k in range(1, n + 1):
        ds = t[start + k] - a
        for i in range(3):
            s1 = 0.0
            s2 = 0.0
            for j in range(n + 1):
                gj = g[i, j]
                s1 += S1[k, j] * gj
                s2 += S2[k, j] * gj
            F[start + k, i] = F[start, i] + half * s1
            Phi[start + k, i] = Phi[start, i] + F[start, i] * ds + half * half * s2
    e1 = 0.0
    e2 = 0.0
    rows = base + 3 * size
    for i in range(3):
        d1 = 0.0
        d2 = 0.0
        for j in range(n + 1):
            d1 += data[rows + j] * g[i, j]
            d2 += data[rows + n + 1 + j] * g[i, j]
        e1 = max(e1, abs(half * d1))
        e2 = max(e2, abs(half * half * d2))
    return e1, e2


@jit
def segment_coefficients(f, start, n, tables, coef, g):
    """Chebyshev coefficients of the segment's interpolant into ``coef[start:start + n + 1]``
    (``g`` as :func:`segment_integrals` leaves it)."""
    offsets, data = tables
    base = offsets[n]
    D = data[base:base + (n + 1) * (n + 1)].reshape((n + 1, n + 1))
    for k in range(n + 1):
        for i in range(3):
            c = 0.0
            for j in range(n + 1):
                c += D[k, j] * g[i, j]
            coef[start + k, i] = c


@jit
def integral_coefficients(c, n):
    """Coefficients (``n + 2``) of ``int_{-1}^x`` of the series ``c[0..n]`` (zero at -1)."""
    out = np.zeros(n + 2)
    for k in range(1, n + 2):
        lo = c[k - 1] * (2.0 if k == 1 else 1.0)
        hi = c[k + 1] if k + 1 <= n else 0.0
        out[k] = (lo - hi) / (2.0 * k)
    sign = -1.0
    total = 0.0
    for k in range(1, n + 2):
        total += sign * out[k]
        sign = -sign
    out[0] = -total
    return out


@jit
def derivative_coefficients(c, n):
    """Coefficients (``n + 1``, the last zero) of ``d/dx`` of the series ``c[0..n]``."""
    out = np.zeros(n + 1)
    for k in range(n, 0, -1):
        out[k - 1] = (out[k + 1] if k + 1 <= n else 0.0) + 2.0 * k * c[k]
    out[0] *= 0.5
    return out


@jit
def clenshaw(c, n, x):
    """``sum_{j=0}^{n} c_j T_j(x)``."""
    b1 = 0.0
    b2 = 0.0
    for j in range(n, 0, -1):
        b1, b2 = 2.0 * x * b1 - b2 + c[j], b1
    return x * b1 - b2 + c[0]


@jit
def segment_at(t, F, Phi, coef, start, n, T, out):
    """``f, F, Phi, df/dt`` at time ``T`` on the segment of nodes ``start..start + n`` into ``out`` (4, 3).

    Per axis: the coefficients ``C1`` of ``int_{-1}^x p`` (:func:`integral_coefficients`),
    then one pass over ``k`` with ``T_k(x)`` and ``U_{k-1}(x)`` by their recurrences:
    ``p = sum c_k T_k``, ``p' = sum k c_k U_{k-1}``, ``int p = sum C1_k T_k`` and the
    second integral ``sum C2_k (T_k(x) - T_k(-1))``, ``C2`` formed from ``C1`` on the fly.
    """
    a = t[start]
    half = 0.5 * (t[start + n] - a)
    x = (T - a) / half - 1.0
    c1 = np.zeros(n + 4)  # C1_0..C1_{n+1}, and zeros read past the end
    for i in range(3):
        for k in range(1, n + 2):
            lo = coef[start + k - 1, i] * (2.0 if k == 1 else 1.0)
            hi = coef[start + k + 1, i] if k + 1 <= n else 0.0
            c1[k] = (lo - hi) / (2.0 * k)
        total = 0.0
        sign = -1.0
        for k in range(1, n + 2):
            total += sign * c1[k]
            sign = -sign
        c1[0] = -total
        p = coef[start, i]
        dp = 0.0
        ip = c1[0]
        jp = 0.0
        t_prev, t_k = 1.0, x  # T_{k-1}, T_k at k = 1
        u_prev, u_k = 0.0, 1.0  # U_{k-2}, U_{k-1} at k = 1
        sign = -1.0  # T_k(-1) at k = 1
        for k in range(1, n + 3):
            if k <= n:
                ck = coef[start + k, i]
                p += ck * t_k
                dp += k * ck * u_k
            ip += c1[k] * t_k
            lo = 2.0 * c1[0] if k == 1 else c1[k - 1]
            jp += (lo - c1[k + 1]) / (2.0 * k) * (t_k - sign)
            t_prev, t_k = t_k, 2.0 * x * t_k - t_prev
            u_prev, u_k = u_k, 2.0 * x * u_k - u_prev
            sign = -sign
        out[0, i] = p
        out[1, i] = F[start, i] + half * ip
        out[2, i] = Phi[start, i] + F[start, i] * (T - a) + half * half * jp
        out[3, i] = dp / half


#: Node count of a piece of length ``L`` (s) before any refinement: the degree that the
#: error estimate settles on in the bench's landings, ``min(5 sqrt(L), 10 + L / 3)``
#: rounded up to even (the nested estimate needs it), 4 for a 0.6 s piece, 12 for 6 s, 26 for 45 s.
NODES_PER_ROOT_SECOND = 5.0
LONG_PIECE_NODES = 10.0
LONG_PIECE_SECONDS_PER_NODE = 3.0
#: Below this length (s) a segment is one linear piece: its integral is below round-off.
TINY_SEGMENT = 1e-3
#: A segment's node count doubles while the nested-rule estimate of ``F(b)`` exceeds
#: ``TOL_F`` (m/s) or that of ``Phi(b)`` exceeds ``TOL_PHI`` (m). The estimate is the
#: error of the half rule; the full rule's is about its square over the scale of ``Phi``.
TOL_F = 1e-5
TOL_PHI = 1e-4


@jit
def node_count(length, refine):
    """Degree of a segment of ``length`` seconds refined ``refine`` times (doublings)."""
    if length < TINY_SEGMENT:
        return 1
    raw = min(NODES_PER_ROOT_SECOND * np.sqrt(length), LONG_PIECE_NODES + length / LONG_PIECE_SECONDS_PER_NODE)
    n = max(int(np.ceil(0.5 * raw)) * 2, 2)
    for _ in range(refine):
        n *= 2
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
    return spectral_integrate_from(t, f, seg_start, seg_n, tables, 0)


@jit
def spectral_integrate_from(t, f, seg_start, seg_n, tables, coef_from):
    """:func:`spectral_integrate` with the coefficients of pieces ``coef_from`` on only
    (the earlier rows of ``coef`` are zero: :func:`fill_coefficients` writes them)."""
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
        err_F[j], err_Phi[j] = segment_integrals(t, f, s, seg_n[j], tables, F, Phi, g)
        if j >= coef_from:
            segment_coefficients(f, s, seg_n[j], tables, coef, g)
    return F, Phi, coef, err_F, err_Phi


@jit
def fill_coefficients(f, seg_start, seg_n, tables, coef, upto):
    """The coefficients of pieces ``0..upto - 1`` into ``coef`` (see :func:`spectral_integrate_from`)."""
    g = np.empty((3, MAX_NODES + 1))
    for j in range(upto):
        _gather(f, seg_start[j], seg_n[j], g)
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
    c = np.empty(MAX_NODES + 1)
    for j in range(seg_n.size):
        s, n = seg_start[j], seg_n[j]
        a, b = t[s], t[s + n]
        if b - shift < TINY_SEGMENT or n == 0:
            continue
        new_a = 0.0 if out == 0 else max(a - shift, 0.0)
        segment_nodes(new_a, b - shift, n, nodes, out)
        half = 0.5 * (b - a)
        for k in range(n + 1):
            x = (nodes[out + k] + shift - a) / half - 1.0
            for i in range(3):
                for q in range(n + 1):
                    c[q] = coef[s + q, i]
                values[out + k, i] = clenshaw(c, n, x)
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
    reach_end = reach(t) if start + n == t.size - 1 else np.inf
    Te = min(T, reach_end)
    segment_at(t, F, Phi, coef, start, n, Te, out)
    if T > Te:
        d = T - Te
        for i in range(3):
            out[2, i] += d * (out[1, i] + 0.5 * d * out[0, i])
            out[1, i] += d * out[0, i]
            out[3, i] = 0.0


@jit
def integrals_at_sorted(t, f, F, Phi, coef, times):
    """``F`` and ``Phi`` at increasing ``times`` (n, 3 each): one set of integrated
    coefficients per piece, then Clenshaw sums (the trajectory on new nodes)."""
    q = times.size
    F_out = np.empty((q, 3))
    Phi_out = np.empty((q, 3))
    last = t.size - 1
    c = np.empty(MAX_NODES + 1)
    c1 = np.empty((3, MAX_NODES + 2))
    c2 = np.empty((3, MAX_NODES + 3))
    piece = -1
    start = n = 0
    vals = np.empty((4, 3))
    for j in range(q):
        T = times[j]
        k = min(max(np.searchsorted(t, T, side="right") - 1, 0), last)
        if k == last:  # past the last node: the continued polynomial, then held
            if last == 0 or not t[last] > t[last - 1]:
                d = T - t[last]
                for i in range(3):
                    F_out[j, i] = F[last, i] + d * f[last, i]
                    Phi_out[j, i] = Phi[last, i] + d * (F[last, i] + 0.5 * d * f[last, i])
                continue
            s, m = piece_of(t, last - 1)
            extended_at(t, F, Phi, coef, s, m, T, vals)
            F_out[j] = vals[1]
            Phi_out[j] = vals[2]
            continue
        s, m = piece_of(t, k)
        if s != piece:
            piece, start, n = s, s, m
            for i in range(3):
                for r in range(n + 1):
                    c[r] = coef[start + r, i]
                c1[i, :n + 2] = integral_coefficients(c, n)
                c2[i, :n + 3] = integral_coefficients(c1[i], n + 1)
        a = t[start]
        half = 0.5 * (t[start + n] - a)
        x = (T - a) / half - 1.0
        for i in range(3):
            F_out[j, i] = F[start, i] + half * clenshaw(c1[i], n + 1, x)
            Phi_out[j, i] = Phi[start, i] + F[start, i] * (T - a) + half * half * clenshaw(c2[i], n + 2, x)
    return F_out, Phi_out
