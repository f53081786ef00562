"""Chebyshev (Clenshaw-Curtis) integration of a forcing on smooth segments, compiled.

Private to the guidance kernels (:mod:`mavguide.guidance.planning._kernels`). A segment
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
One segment at a time here; the run of pieces a forcing is made of is
:mod:`mavguide.guidance.planning._pieces`.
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
    errors = segment_integrals(t, f, start, n, tables, F, Phi, g, False)
    segment_coefficients(f, start, n, tables, coef, g)
    return errors


@jit
def gather_samples(f, start, n, g):
    """The samples of the segment axis by axis into ``g`` (3, n + 1): contiguous rows vectorise."""
    for j in range(n + 1):
        for i in range(3):
            g[i, j] = f[start + j, i]


@jit
def segment_integrals(t, f, start, n, tables, F, Phi, g, altitude_only):
    """:func:`segment_integrate` without the coefficients (the iterations need them only
    where ``H`` is evaluated); ``g`` holds the samples axis by axis afterwards.

    ``altitude_only``: ``Phi`` at the inner nodes of the vertical axis alone (the
    perturbation depends on the position only through the altitude), at the end of all
    three (the next segment starts there); what an iteration needs, a third less work.
    """
    offsets, data = tables
    size = (n + 1) * (n + 1)
    base = offsets[n]
    half = 0.5 * (t[start + n] - t[start])
    a = t[start]
    gather_samples(f, start, n, g)
    S1 = data[base + size:base + 2 * size].reshape((n + 1, n + 1))
    S2 = data[base + 2 * size:base + 3 * size].reshape((n + 1, n + 1))
    for k in range(1, n + 1):
        ds = t[start + k] - a
        skip = 2 if altitude_only and k < n else 0  # axes without Phi here
        for i in range(skip):
            s1 = 0.0
            for j in range(n + 1):
                s1 += S1[k, j] * g[i, j]
            F[start + k, i] = F[start, i] + half * s1
        for i in range(skip, 3):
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


#: ``1 / (2 k)`` for ``k = 1..MAX_NODES + 2``, at index ``k - 1``: the integrated series divide by it,
#: and a division costs several multiplications (compiled in as a constant).
INVERSE_2K = 0.5 / np.arange(1, MAX_NODES + 3)


@jit
def _integrate_series(C, i, n):
    """``C[i, 1]`` and ``C[i, 2]``: the series of ``int_{-1}^x`` of ``C[i, 0]`` (degree ``n``,
    zero past it) and of that. Indexed in place: array views cost reference counting."""
    for q in (1, 2):
        m = n + q - 1  # degree of the series integrated
        total = 0.0
        sign = -1.0
        for k in range(1, m + 2):
            lo = C[i, q - 1, k - 1] * (2.0 if k == 1 else 1.0)
            C[i, q, k] = (lo - C[i, q - 1, k + 1]) * INVERSE_2K[k - 1]
            total += sign * C[i, q, k]
            sign = -sign
        C[i, q, 0] = -total


@jit
def segment_series(coef, start, n, C):
    """Per axis ``i``: ``C[i, 0]`` the series ``c`` of ``p`` on the segment of nodes
    ``start..start + n``, ``C[i, 1]`` that of ``int_{-1}^x p``, ``C[i, 2]`` of its integral
    (zero-padded; ``C`` at least (3, 3, n + 5)). What :func:`series_at` evaluates."""
    for i in range(3):
        for q in range(3):
            for k in range(n + 5):
                C[i, q, k] = 0.0
        for k in range(n + 1):
            C[i, 0, k] = coef[start + k, i]
        _integrate_series(C, i, n)


@jit
def segment_at(t, F, Phi, coef, start, n, T, out):
    """``f, F, Phi, df/dt`` at time ``T`` on the segment of nodes ``start..start + n`` into ``out`` (4, 3)."""
    C = np.empty((3, 3, n + 5))
    segment_series(coef, start, n, C)
    series_at(t, F, Phi, C, start, n, T, out)


@jit
def series_at(t, F, Phi, C, start, n, T, out):
    """:func:`segment_at` from the segment's :func:`segment_series` ``C``.

    One pass over ``k`` with ``T_k(x)`` and ``U_{k-1}(x)`` by their recurrences, shared
    by the axes: ``p = sum c_k T_k``, ``p' = sum k c_k U_{k-1}``, ``int p = sum C1_k T_k``,
    ``int int p = sum C2_k T_k``. The twelve sums are independent, so they overlap.
    """
    a = t[start]
    half = 0.5 * (t[start + n] - a)
    x = (T - a) / half - 1.0
    px, py, pz = C[0, 0, 0], C[1, 0, 0], C[2, 0, 0]
    dx = dy = dz = 0.0
    ix, iy, iz = C[0, 1, 0], C[1, 1, 0], C[2, 1, 0]
    jx, jy, jz = C[0, 2, 0], C[1, 2, 0], C[2, 2, 0]
    t_prev, t_k = 1.0, x  # T_{k-1}, T_k at k = 1
    u_prev, u_k = 0.0, 1.0  # U_{k-2}, U_{k-1} at k = 1
    for k in range(1, n + 3):
        ku = k * u_k
        px += C[0, 0, k] * t_k
        py += C[1, 0, k] * t_k
        pz += C[2, 0, k] * t_k
        dx += C[0, 0, k] * ku
        dy += C[1, 0, k] * ku
        dz += C[2, 0, k] * ku
        ix += C[0, 1, k] * t_k
        iy += C[1, 1, k] * t_k
        iz += C[2, 1, k] * t_k
        jx += C[0, 2, k] * t_k
        jy += C[1, 2, k] * t_k
        jz += C[2, 2, k] * t_k
        t_prev, t_k = t_k, 2.0 * x * t_k - t_prev
        u_prev, u_k = u_k, 2.0 * x * u_k - u_prev
    ds = T - a
    half2 = half * half
    out[0, 0], out[0, 1], out[0, 2] = px, py, pz
    out[1, 0], out[1, 1], out[1, 2] = F[start, 0] + half * ix, F[start, 1] + half * iy, F[start, 2] + half * iz
    out[2, 0] = Phi[start, 0] + F[start, 0] * ds + half2 * jx
    out[2, 1] = Phi[start, 1] + F[start, 1] * ds + half2 * jy
    out[2, 2] = Phi[start, 2] + F[start, 2] * ds + half2 * jz
    out[3, 0], out[3, 1], out[3, 2] = dx / half, dy / half, dz / half


@jit
def series_value(C, n, x, out, row):
    """``p(x)`` of the three axes' series ``C[i, 0]`` (:func:`segment_series`) into ``out[row]``."""
    px, py, pz = C[0, 0, 0], C[1, 0, 0], C[2, 0, 0]
    t_prev, t_k = 1.0, x
    for k in range(1, n + 1):
        px += C[0, 0, k] * t_k
        py += C[1, 0, k] * t_k
        pz += C[2, 0, k] * t_k
        t_prev, t_k = t_k, 2.0 * x * t_k - t_prev
    out[row, 0], out[row, 1], out[row, 2] = px, py, pz
