"""Anderson acceleration of Algorithm 1's fixed point on the forcing samples, compiled.

Private to :func:`mavguide.guidance.planning._kernels.iterate` (spectral method). On fixed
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

#: ``g`` and ``r`` (DEPTH, 3 K: the samples flat), a ring whose newest slot is ``state[0]``; ``state[1]``
#: residuals stored; ``dots`` (DEPTH, DEPTH) the products ``r_i . r_j`` of the slots; ``A``, ``b``
#: and ``slot`` the least-squares problem's work space (kept: a plan takes a step per iteration).
Memory = namedtuple("Memory", "g r dots state A b slot")


@jit
def anderson_memory(K):
    """An empty :data:`Memory` for ``K`` nodes."""
    return Memory(np.zeros((DEPTH, 3 * K)), np.zeros((DEPTH, 3 * K)), np.zeros((DEPTH, DEPTH)),
                  np.array([DEPTH - 1, 0]), np.empty((DEPTH, DEPTH)), np.empty(DEPTH),
                  np.empty(DEPTH + 1, dtype=np.int64))


@jit
def anderson_step(memory, x, g):
    """The next samples after ``x`` mapped to ``g``, written over ``g`` (a fresh map's samples,
    which the memory has copied), and returned; ``g`` as it is while one residual is stored."""
    G, R, dots, state, A, b, slot = memory
    head = (state[0] + 1) % DEPTH
    state[0] = head
    state[1] = min(state[1] + 1, DEPTH)
    # Flat views: one contiguous loop over all samples vectorises.
    xs = x.reshape(-1)
    gs = g.reshape(-1)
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
    for j in range(q + 1):
        slot[j] = (head - j) % DEPTH
    for i in range(q):
        si, ti = slot[i], slot[i + 1]
        b[i] = dots[si, head] - dots[ti, head]
        for j in range(q):
            sj, tj = slot[j], slot[j + 1]
            A[i, j] = dots[si, sj] - dots[si, tj] - dots[ti, sj] + dots[ti, tj]
    if not _solve(A, b, q):
        state[1] = 1  # the old residuals are (near) dependent: start again from this one
        return g
    for j in range(q):
        G_new, G_old = G[slot[j]], G[slot[j + 1]]
        w = b[j]
        for k in range(size):
            gs[k] -= w * (G_new[k] - G_old[k])
    return g


@jit
def _solve(A, b, q):
    """``b[:q] <- A[:q, :q]^-1 b[:q]`` in place, ``A`` small symmetric positive semi-definite
    (Gauss, no pivoting); False, and ``A``, ``b`` spoilt, if it is singular."""
    scale = 0.0
    for i in range(q):
        scale = max(scale, A[i, i])
    for i in range(q):
        if not A[i, i] > SINGULAR * scale:
            return False
        for k in range(i + 1, q):
            w = A[k, i] / A[i, i]
            for j in range(i, q):
                A[k, j] -= w * A[i, j]
            b[k] -= w * b[i]
    for i in range(q - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, q):
            s -= A[i, k] * b[k]
        b[i] = s / A[i, i]
    for i in range(q):
        if not np.isfinite(b[i]):
            return False
    return True
