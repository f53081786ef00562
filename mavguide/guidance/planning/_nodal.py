"""Integration of samples on nodes: the cubic Hermite rule and the paper's simple rules, compiled.

Private to the guidance kernels (:mod:`mavguide.guidance.planning._kernels`, which re-exports
these names). The nodes are ``M`` uniform ones with doubled nodes at the gust
switches (a jump of ``f`` sits on a zero-length segment); ``F`` and ``Phi`` are the
cumulative first and second integrals at the nodes of the method's interpolant.
The spectral method's pieces are in :mod:`mavguide.guidance.planning._pieces`.
"""
from __future__ import annotations

import numpy as np

from mavguide.model.jit import jit

LINEAR, TRAPEZOID, RECTANGLE, CUBIC, SPECTRAL = 0, 1, 2, 3, 4
METHOD_CODES = {"cubic": CUBIC, "linear": LINEAR, "trapezoid": TRAPEZOID, "rectangle": RECTANGLE,
                "spectral": SPECTRAL}


@jit
def node_slopes(t, f):
    """Slopes ``df/dt`` at the nodes for the cubic (Hermite) interpolant.

    Each run of strictly increasing nodes (runs are separated by doubled nodes,
    the jumps) gets the derivative of the quadratic through three neighbouring
    samples: centred inside the run, one-sided at its ends. Both are exact for
    quadratics, so the cubic method integrates quadratics exactly, and its
    error is O(h^4) on smooth pieces.
    """
    K = t.size
    m = np.zeros((K, 3))
    start = 0
    while start < K:
        end = start  # last node of this run
        while end + 1 < K and t[end + 1] > t[end]:
            end += 1
        n = end - start + 1
        if n == 2:
            for i in range(3):
                m[start, i] = m[end, i] = (f[end, i] - f[start, i]) / (t[end] - t[start])
        elif n >= 3:
            for k in range(start, end + 1):
                c = min(max(k, start + 1), end - 1)  # centre of the three samples
                _quadratic_slope(t, f, c, t[k], m, k)
        start = end + 1
    return m


@jit
def _quadratic_slope(t, f, c, x, m, k):
    """Write into ``m[k]`` the slope at ``x`` of the quadratic through nodes c-1, c, c+1."""
    t0, t1, t2 = t[c - 1], t[c], t[c + 1]
    for i in range(3):
        f0, f1, f2 = f[c - 1, i], f[c, i], f[c + 1, i]
        # Derivative of the Lagrange form.
        m[k, i] = (f0 * (2 * x - t1 - t2) / ((t0 - t1) * (t0 - t2))
                   + f1 * (2 * x - t0 - t2) / ((t1 - t0) * (t1 - t2))
                   + f2 * (2 * x - t0 - t1) / ((t2 - t0) * (t2 - t1)))


@jit
def integrate(t, f, m, method):
    """Cumulative ``F = int f`` and ``Phi = int F`` at the nodes (see Forcing.from_samples).

    Not for the spectral method, whose forcing also carries its coefficients
    (:func:`spectral_forcing_arrays`).
    """
    if method == SPECTRAL:
        raise ValueError("a spectral forcing is built by algorithm1.spectral_forcing, not from_samples")
    K = t.size
    F = np.zeros((K, 3))
    Phi = np.zeros((K, 3))
    for k in range(K - 1):
        h = t[k + 1] - t[k]
        for i in range(3):
            lo = f[k, i]
            hi = f[k + 1, i]
            if method == CUBIC:
                # Exact integrals of the Hermite cubic with end slopes m[k], m[k+1].
                F[k + 1, i] = F[k, i] + 0.5 * h * (lo + hi) + h * h * (m[k, i] - m[k + 1, i]) / 12.0
                Phi[k + 1, i] = (Phi[k, i] + h * F[k, i] + h * h * (7.0 * lo + 3.0 * hi) / 20.0
                                 + h ** 3 * (m[k, i] / 20.0 - m[k + 1, i] / 30.0))
            elif method == RECTANGLE:
                F[k + 1, i] = F[k, i] + h * lo
                Phi[k + 1, i] = Phi[k, i] + h * (F[k, i] + 0.5 * h * lo)
            else:
                F[k + 1, i] = F[k, i] + 0.5 * h * (lo + hi)
                if method == LINEAR:
                    Phi[k + 1, i] = Phi[k, i] + h * (F[k, i] + h * (2.0 * lo + hi) / 6.0)
                else:
                    Phi[k + 1, i] = Phi[k, i] + 0.5 * h * (F[k, i] + F[k + 1, i])
    return F, Phi


@jit
def hermite_at(f, F, Phi, m, k, h, s, out):
    """Value, integrals and slope of the Hermite cubic of segment ``k`` at offset ``s``."""
    U = s / h
    U2, U3 = U * U, U * U * U
    U4, U5 = U3 * U, U3 * U2
    # Basis H00, H10, H01, H11; their integrals IH = int_0^U H and JH = int_0^U IH.
    H = (2 * U3 - 3 * U2 + 1, U3 - 2 * U2 + U, -2 * U3 + 3 * U2, U3 - U2)
    dH = (6 * U2 - 6 * U, 3 * U2 - 4 * U + 1, -6 * U2 + 6 * U, 3 * U2 - 2 * U)
    IH = (U4 / 2 - U3 + U, U4 / 4 - 2 * U3 / 3 + U2 / 2, -U4 / 2 + U3, U4 / 4 - U3 / 3)
    JH = (U5 / 10 - U4 / 4 + U2 / 2, U5 / 20 - U4 / 6 + U3 / 6, -U5 / 10 + U4 / 4, U5 / 20 - U4 / 12)
    for i in range(3):
        c = (f[k, i], h * m[k, i], f[k + 1, i], h * m[k + 1, i])
        p = c[0] * H[0] + c[1] * H[1] + c[2] * H[2] + c[3] * H[3]
        dp = (c[0] * dH[0] + c[1] * dH[1] + c[2] * dH[2] + c[3] * dH[3]) / h
        ip = c[0] * IH[0] + c[1] * IH[1] + c[2] * IH[2] + c[3] * IH[3]
        jp = c[0] * JH[0] + c[1] * JH[1] + c[2] * JH[2] + c[3] * JH[3]
        out[0, i] = p
        out[1, i] = F[k, i] + h * ip
        out[2, i] = Phi[k, i] + s * F[k, i] + h * h * jp
        out[3, i] = dp


@jit
def build_nodes(t_end, M, switch_nodes, gust_t, t0):
    """``M`` uniform nodes on ``[0, t_end]`` plus a doubled node at each gust switch.

    Returns the nodes and the gust row in force at each: ``j`` (before switch
    ``j``) on the first of a pair, ``j + 1`` on the second, so a jump of ``f``
    sits on a zero-length segment. Assigning the pairs' rows here, rather than
    looking their times up again, is immune to rounding of ``t0 + (switch - t0)``
    (a uniform node within an ulp of a switch is still looked up by its time).
    """
    base = np.linspace(0.0, t_end, M)
    lo = np.searchsorted(gust_t, t0, side="right")
    hi = np.searchsorted(gust_t, t0 + t_end, side="left")
    n_sw = hi - lo if switch_nodes else 0
    nodes = np.empty(M + 2 * n_sw)
    rows = np.empty(M + 2 * n_sw, dtype=np.int64)
    j = lo  # next switch to insert
    out = 0
    for b in range(M):
        while j < lo + n_sw and gust_t[j] - t0 <= base[b]:
            s = gust_t[j] - t0
            nodes[out] = s
            rows[out] = j
            nodes[out + 1] = s
            rows[out + 1] = j + 1
            out += 2
            j += 1
        nodes[out] = base[b]
        rows[out] = np.searchsorted(gust_t, t0 + base[b], side="right")
        out += 1
    return nodes, rows
