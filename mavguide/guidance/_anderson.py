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
DEPTH = 8
#: Relative pivot below which the least-squares problem is singular: plain step.
SINGULAR = 1e-12

#: ``g`` and ``r`` (DEPTH, 3 K: the samples flat), a ring whose newest slot is ``state[0]``; ``state[1]``
#: residuals stored; ``dots`` (DEPTH, DEPTH) the products ``r_i . r_j`` of the slots.
Memory = namedtuple("Memory", "g r dots state")


@jit
def anderson_memory(K):
    """An empty :data:`Memory` for ``K`` nodes."""
    return Memory(np.zeros((DEPTH, 3 * K)), np.zeros((DEPTH, 3 * K)), np.zeros((DEPTH, DEPTH)),
                  np.array([DEPTH - 1, 0]))


@jit
def anderson_step(memory, x, g):
    """The next samples after ``x`` mapped to ``g``; ``g`` itself while one residual is stored."""
    G, R, dots, state = memory
    head = (state[0] + 1) % DEPTH
    state[0] = head
    state[1] = min(state[1] + 1, DEPTH)
    # Flat views: one contiguous loop over all samples vectorises.
    xs = np.ascontiguousarray(x).reshape(-1)
    gs = np.ascontiguousarray(g).reshape(-1)
    size = gs.size
    G_head = G[head]
    R_head = R[head]
    for k in range(size):
        G_head[k] = gs[k]
        R_head[k] = gs[k] - xs[k]
    for j in range(DEPTH):
        R_j = R[j]
        d = 0.0
        for k in range(size):
            d += R_head[k] * R_j[k]
        dots[head, j] = dots[j, head] = d
    q = state[1] - 1  # unknowns
    if q == 0:
        return g
    # Column j of dR is r(age j) - r(age j + 1); its products follow from the slots' dots.
    slot = np.empty(q + 1, dtype=np.int64)
    for j in range(q + 1):
        slot[j] = (head - j) % DEPTH
    A = np.empty((q, q))
    b = np.empty(q)
    for i in range(q):
        si, ti = slot[i], slot[i + 1]
        b[i] = dots[si, head] - dots[ti, head]
        for j in range(q):
            sj, tj = slot[j], slot[j + 1]
            A[i, j] = dots[si, sj] - dots[si, tj] - dots[ti, sj] + dots[ti, tj]
    gamma = _solve(A, b)
    if not np.all(np.isfinite(gamma)):
        state[1] = 1  # the old residuals are (near) dependent: start again from this one
        return g
    out = gs.copy()
    for j in range(q):
        G_new, G_old = G[slot[j]], G[slot[j + 1]]
        w = gamma[j]
        for k in range(size):
            out[k] -= w * (G_new[k] - G_old[k])
    return out.reshape(g.shape)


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
