"""Anderson acceleration of Algorithm 1's fixed point on the forcing samples, compiled.

Private to :func:`mavguide.guidance._kernels.iterate` (spectral method). On fixed
nodes an iteration is a map ``g`` from the samples ``x`` of the forcing to the
samples of ``f`` along the linear solution that forcing gives. The plain
iteration ``x <- g(x)`` contracts by ~0.3 per step, with alternating signs;
Anderson's type-II step with the last :data:`DEPTH` residuals ``r = g(x) - x``,

    x_new = g_k - dG gamma,   gamma = argmin | r_k - dR gamma |,

(``dG``, ``dR`` the differences of successive ``g`` and ``r``) reaches the same
fixed point in fewer maps (``docs/derivations.md``, "Fewer iterations"). The
linear solve is linear in the samples, so mixing samples is mixing forcings.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from mavguide.model.jit import jit

#: Residuals kept (the least-squares problem has ``DEPTH - 1`` unknowns).
DEPTH = 5
#: Relative pivot below which the least-squares problem is singular: plain step.
SINGULAR = 1e-12

#: ``g`` (DEPTH, K, 3) and ``r`` likewise, newest first, and ``count`` (1,) of them stored.
Memory = namedtuple("Memory", "g r count")


@jit
def anderson_memory(K):
    """An empty :data:`Memory` for ``K`` nodes."""
    return Memory(np.zeros((DEPTH, K, 3)), np.zeros((DEPTH, K, 3)), np.zeros(1, dtype=np.int64))


@jit
def anderson_step(memory, x, g):
    """The next samples after ``x`` mapped to ``g``; ``g`` itself while one residual is stored."""
    G, R, count = memory
    for j in range(DEPTH - 1, 0, -1):
        G[j] = G[j - 1]
        R[j] = R[j - 1]
    G[0] = g
    R[0] = g - x
    count[0] = min(count[0] + 1, DEPTH)
    q = count[0] - 1  # unknowns
    if q == 0:
        return g
    dR = np.empty((q, g.size))
    for j in range(q):
        dR[j] = (R[j] - R[j + 1]).ravel()
    A = dR @ dR.T
    b = dR @ R[0].ravel()
    gamma = _solve(A, b)
    if not np.all(np.isfinite(gamma)):
        count[0] = 1  # the old residuals are (near) dependent: start again from this one
        return g
    out = g.copy()
    for j in range(q):
        out -= gamma[j] * (G[j] - G[j + 1])
    return out


@jit
def _solve(A, b):
    """``A^-1 b`` of a small symmetric positive semi-definite ``A`` (Gauss, no pivoting); NaN if singular."""
    q = b.size
    M = A.copy()
    y = b.copy()
    scale = 0.0
    for i in range(q):
        scale = max(scale, M[i, i])
    for i in range(q):
        if not M[i, i] > SINGULAR * scale:
            return np.full(q, np.nan)
        for k in range(i + 1, q):
            w = M[k, i] / M[i, i]
            M[k, i:] -= w * M[i, i:]
            y[k] -= w * y[i]
    out = np.empty(q)
    for i in range(q - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, q):
            s -= M[i, k] * out[k]
        out[i] = s / M[i, i]
    return out
