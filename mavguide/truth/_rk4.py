"""Compiled fixed-substep RK4 of the true dynamics (numba), plain numbers in and out.

Why compiled: the state is six numbers, so as numpy calls (or through
``solve_ivp``) every right-hand side costs a dozen small-array operations whose
per-call overhead (~1 us each) dominates; one 20 ms plant step cost ~0.6 ms. As
scalar loops a whole step (16 right-hand sides) costs well under a microsecond.
Everything here is private: the ``"rk4"`` method of
:func:`mavguide.truth.integrate.integrate` wraps it.

The physics is the one compiled :func:`mavguide.model.perturbation.perturbation`
with its packed constants ``phys``; the numba settings (``error_model="numpy"``:
a bad state propagates NaN, the caller checks) are those of :mod:`mavguide.model.jit`.
A thrust law is a kind code with ``u0``, ``u1`` (3,) and ``origin``
(:class:`mavguide.truth.laws.ThrustLaw`).
"""
from __future__ import annotations

import math

import numpy as np

from mavguide.model.jit import jit
from mavguide.model.perturbation import perturbation

#: Thrust law codes (mavguide.truth.laws VECTOR, HOLD, COAST, LINEAR).
K_VECTOR, K_HOLD, K_COAST, K_LINEAR = 0, 1, 2, 3

#: :func:`run` outcomes: the end was reached; z crossed 0 in the substep returned;
#: the state turned non-finite.
S_END, S_CROSSED, S_NON_FINITE = 0, 1, -1
#: Substeps of one gust piece beyond which its count is taken as not a number (NaN or infinite span).
MAX_SUBSTEPS = 2.0**62


@jit
def clip(ux, uy, uz, limit):
    """``(u, clipped)`` with ``u`` scaled down to magnitude ``limit`` (<= 0: no limit)."""
    if limit <= 0.0:
        return ux, uy, uz, False
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    if norm <= limit:
        return ux, uy, uz, False
    s = limit / norm
    return ux * s, uy * s, uz * s, True


@jit
def _derivative(t, y, out, kind, u0, u1, origin, limit, wx, wy, phys):
    """``out = (v, f + u)`` at time ``t``; returns whether the thrust was clipped here."""
    fx, fy, fz = perturbation(y[2], y[3], y[4], y[5], wx, wy, phys)
    clipped = False
    if kind == K_HOLD:
        # u = -f exactly, so f + u is exactly 0 unless the limit clips it.
        ux, uy, uz, clipped = clip(-fx, -fy, -fz, limit)
    elif kind == K_LINEAR:
        s = t - origin
        ux, uy, uz, clipped = clip(u0[0] + u1[0] * s, u0[1] + u1[1] * s, u0[2] + u1[2] * s, limit)
    else:
        ux, uy, uz = u0[0], u0[1], u0[2]  # VECTOR (clipped once by run) or COAST (zeros)
    out[0], out[1], out[2] = y[3], y[4], y[5]
    out[3], out[4], out[5] = fx + ux, fy + uy, fz + uz
    return clipped


@jit
def _rk4(t, y, h, out, work, kind, u0, u1, origin, limit, wx, wy, phys):
    """One classical RK4 step of size ``h`` from ``(t, y)`` into ``out``; returns clipped."""
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    c = _derivative(t, y, k1, kind, u0, u1, origin, limit, wx, wy, phys)
    for i in range(6):
        tmp[i] = y[i] + 0.5 * h * k1[i]
    c |= _derivative(t + 0.5 * h, tmp, k2, kind, u0, u1, origin, limit, wx, wy, phys)
    for i in range(6):
        tmp[i] = y[i] + 0.5 * h * k2[i]
    c |= _derivative(t + 0.5 * h, tmp, k3, kind, u0, u1, origin, limit, wx, wy, phys)
    for i in range(6):
        tmp[i] = y[i] + h * k3[i]
    c |= _derivative(t + h, tmp, k4, kind, u0, u1, origin, limit, wx, wy, phys)
    for i in range(6):
        out[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return c


@jit
def _constant_thrust(kind, u0, limit):
    """The thrust of a VECTOR law after the limit (zeros for COAST), and whether it clipped."""
    u = np.zeros(3)
    clipped = False
    if kind == K_VECTOR:
        u[0], u[1], u[2], clipped = clip(u0[0], u0[1], u0[2], limit)
    elif kind != K_COAST:
        u[:] = u0
    return u, clipped


@jit
def substep(t, y, h, kind, u0, u1, origin, limit, wx, wy, phys):
    """One RK4 step of size ``h`` from ``(t, y)`` in the gust ``(wx, wy)``: the new state."""
    out = np.empty(6)
    u, _ = _constant_thrust(kind, u0, limit)
    _rk4(t, y, h, out, np.empty((5, 6)), kind, u, u1, origin, limit, wx, wy, phys)
    return out


@jit
def run(t0, r0, v0, t_end, kind, u0, u1, origin, limit, h_max, gust_t, gust_w, phys, ground):
    """Integrate from ``(t0, r0, v0)`` to ``t_end`` under a thrust law.

    The interval is cut at the gust switches strictly inside it (the wind of a
    piece is the row in force at its start, as ``GustProfile.at``); each piece is
    split into equal RK4 substeps of at most ``h_max``. With ``ground``, a
    downward crossing of ``z = 0`` (``z >= 0`` at a substep start, ``<= 0`` at its
    end) stops the run at the start of that substep, for the touchdown locator.

    Returns
    -------
    status : int
        :data:`S_END`, :data:`S_CROSSED` or :data:`S_NON_FINITE`.
    t : float
        ``t_end``, or the start of the crossing substep.
    r, v : ndarray, shape (3,)
        The state at ``t``.
    clipped : bool
        The thrust limit acted (in the crossing substep included).
    h : float
        Length of the crossing substep.
    row : int
        Gust row of the crossing substep.
    """
    y = np.empty(6)
    y[:3] = r0
    y[3:] = v0
    nxt = np.empty(6)
    work = np.empty((5, 6))
    u, clipped = _constant_thrust(kind, u0, limit)
    j = np.searchsorted(gust_t, t0, side="right")  # gust row in force at t0
    a = t0
    while True:
        # The last piece ends at t_end; the row index stops at gust_t.size (gust_w's last row)
        # whatever t_end is, NaN included.
        last = not (j < gust_t.size and gust_t[j] < t_end)
        b = t_end if last else gust_t[j]
        wx, wy = gust_w[j, 0], gust_w[j, 1]
        # The 1e-9 slack keeps 0.02 / 0.005 from becoming five substeps by rounding; a count that
        # is not a finite number (a NaN or infinite span) is one substep, whose state is then NaN.
        steps = (b - a) / h_max - 1e-9
        n = max(1, int(math.ceil(steps))) if steps < MAX_SUBSTEPS else 1
        h = (b - a) / n
        for k in range(n):
            s = a + k * h
            clipped |= _rk4(s, y, h, nxt, work, kind, u, u1, origin, limit, wx, wy, phys)
            if ground and y[2] >= 0.0 and nxt[2] <= 0.0:
                return S_CROSSED, s, y[:3].copy(), y[3:].copy(), clipped, h, j
            y[:] = nxt
        if last:
            break
        a = b
        j += 1
    status = S_END
    for i in range(6):
        if not math.isfinite(y[i]):
            status = S_NON_FINITE
    return status, t_end, y[:3].copy(), y[3:].copy(), clipped, 0.0, j
