"""Compiled kernel of one plant step (numba): fixed-step RK4 on scalars.

Why compiled: the state is six numbers, so as numpy calls (or through
``solve_ivp``) every right-hand side costs a dozen small-array operations whose
per-call overhead (~1 us each) dominates; one 20 ms step cost ~0.6 ms. As scalar
loops a whole step (16 right-hand sides) costs well under a microsecond and the
Python call around it a few microseconds. Everything here is private:
:class:`mavguide.truth.dynamics.Dynamics` wraps it.

The physics is :func:`mavguide.model.physics.perturbation` written out for one state
(the pattern of :func:`mavguide.guidance._kernels.perturbation_at_nodes`); its constants
are passed in by :func:`physics_params` from :mod:`mavguide.model.physics`, so there is
one source for them. ``error_model="numpy"`` makes a bad state (e.g. above the
ISA model's range, where the density is NaN) propagate NaN instead of raising
inside the kernel; the caller checks the flag it returns.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from mavguide.model.physics import GM, ISA_EXPONENT, LAPSE, R_EARTH, RHO0, T0, Vehicle

#: Thrust law codes (mavguide.truth.dynamics.VECTOR, HOLD, COAST).
K_VECTOR, K_HOLD, K_COAST = 0, 1, 2

#: Root-finder limit for the touchdown instant; bisection alone needs ~55 halvings
#: to go from one substep to one ulp, safeguarded Newton takes 2..4 iterations.
_LOCATE_ITERATIONS = 100


def physics_params(vehicle: Vehicle) -> np.ndarray:
    """The constants the kernel needs, from :mod:`mavguide.model.physics`, as one array.

    ``(C_D / 2m, A_x, A_y, A_z, GM, R_E, rho0, L / T0, ISA exponent)``.
    """
    return np.array([vehicle.drag_factor, *vehicle.areas, GM, R_EARTH, RHO0, LAPSE / T0, ISA_EXPONENT])


@njit(cache=True, error_model="numpy")
def perturbation(z, vx, vy, vz, wx, wy, phys):
    """``f = a_d + a_w + a_g`` at one state (physics.perturbation for scalars)."""
    kd, a_x, a_y, a_z = phys[0], phys[1], phys[2], phys[3]
    gm, r_earth, rho0, lapse_over_t0, exponent = phys[4], phys[5], phys[6], phys[7], phys[8]
    k_rho = kd * (rho0 * (1.0 - lapse_over_t0 * z) ** exponent)
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    fx = -k_rho * speed * (a_x * vx) + k_rho * (a_x * abs(wx) * wx)
    fy = -k_rho * speed * (a_y * vy) + k_rho * (a_y * abs(wy) * wy)
    fz = -k_rho * speed * (a_z * vz) - gm / (r_earth + z) ** 2
    return fx, fy, fz


@njit(cache=True, error_model="numpy")
def clip(ux, uy, uz, limit):
    """``(u, clipped)`` with ``u`` scaled down to magnitude ``limit`` (<= 0: no limit)."""
    if limit <= 0.0:
        return ux, uy, uz, False
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    if norm <= limit:
        return ux, uy, uz, False
    s = limit / norm
    return ux * s, uy * s, uz * s, True


@njit(cache=True, error_model="numpy")
def _derivative(y, out, kind, u, wx, wy, phys, limit):
    """``out = (v, f + u)``; returns whether the HOLD thrust was clipped here."""
    fx, fy, fz = perturbation(y[2], y[3], y[4], y[5], wx, wy, phys)
    clipped = False
    if kind == K_HOLD:
        # u = -f exactly, so f + u is exactly 0 unless the limit clips it.
        ux, uy, uz, clipped = clip(-fx, -fy, -fz, limit)
    else:
        ux, uy, uz = u[0], u[1], u[2]  # VECTOR (already clipped) or COAST (zeros)
    out[0], out[1], out[2] = y[3], y[4], y[5]
    out[3], out[4], out[5] = fx + ux, fy + uy, fz + uz
    return clipped


@njit(cache=True, error_model="numpy")
def _rk4(y, h, out, work, kind, u, wx, wy, phys, limit):
    """One classical RK4 step of size ``h`` from ``y`` into ``out``; returns clipped."""
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    c = _derivative(y, k1, kind, u, wx, wy, phys, limit)
    for i in range(6):
        tmp[i] = y[i] + 0.5 * h * k1[i]
    c |= _derivative(tmp, k2, kind, u, wx, wy, phys, limit)
    for i in range(6):
        tmp[i] = y[i] + 0.5 * h * k2[i]
    c |= _derivative(tmp, k3, kind, u, wx, wy, phys, limit)
    for i in range(6):
        tmp[i] = y[i] + h * k3[i]
    c |= _derivative(tmp, k4, kind, u, wx, wy, phys, limit)
    for i in range(6):
        out[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return c


@njit(cache=True, error_model="numpy")
def _locate_ground(y, h, z_end, out, work, kind, u, wx, wy, phys, limit, t_scale):
    """Time ``tau`` in ``[0, h]`` at which ``z`` of an RK4 step of size ``tau`` from ``y``
    is zero, and that state in ``out``; ``z(0) >= 0 >= z_end = z(h)``.

    Safeguarded Newton on ``g(tau) = z(RK4(y, tau))``: ``g'(tau)`` is ``v_z`` of the
    step's result up to the method's O(tau^4) error, so Newton converges in a
    few iterations; the bracket and bisection keep it safe for a grazing touchdown.
    Re-integrating with a shorter step keeps the located state as accurate as any
    other RK4 step (no interpolant). Stops at a time resolution of a few ulp of
    ``t_scale``, the absolute time.
    """
    if y[2] == 0.0:
        for i in range(6):
            out[i] = y[i]
        return 0.0, False
    lo, hi = 0.0, h
    tau = h * y[2] / (y[2] - z_end)  # secant guess
    tol = 4.0 * 2.220446049250313e-16 * max(abs(t_scale), h)
    clipped = False
    for _ in range(_LOCATE_ITERATIONS):
        clipped |= _rk4(y, tau, out, work, kind, u, wx, wy, phys, limit)
        g = out[2]
        if g == 0.0:
            return tau, clipped
        if g > 0.0:
            lo = tau
        else:
            hi = tau
        vz = out[5]
        new = tau - g / vz if vz < 0.0 else -1.0
        if not (lo < new < hi):
            new = 0.5 * (lo + hi)
        if abs(new - tau) <= tol or hi - lo <= tol:
            tau = new
            break
        tau = new
    clipped |= _rk4(y, tau, out, work, kind, u, wx, wy, phys, limit)
    return tau, clipped


@njit(cache=True, error_model="numpy")
def step(t0, r0, v0, dt, kind, vector, limit, h_max, gust_t, gust_w, phys):
    """Integrate ``[t0, t0 + dt]`` under a thrust law; stop at touchdown.

    The interval is cut at the gust switches strictly inside it (the wind of a
    piece is the row in force at its start, as ``GustProfile.at``); each piece is
    split into equal RK4 substeps of at most ``h_max``. A downward crossing of
    ``z = 0`` (``z >= 0`` at a substep start, ``<= 0`` at its end) is located
    inside that substep.

    Returns
    -------
    t : float
        ``t0 + dt`` or the touchdown instant.
    r, v : ndarray, shape (3,)
    touchdown, clipped, finite : bool
    """
    y = np.empty(6)
    nxt = np.empty(6)
    work = np.empty((5, 6))
    for i in range(3):
        y[i] = r0[i]
        y[3 + i] = v0[i]
    u = np.zeros(3)
    clipped = False
    if kind == K_VECTOR:
        u[0], u[1], u[2], clipped = clip(vector[0], vector[1], vector[2], limit)
    t_end = t0 + dt
    j = np.searchsorted(gust_t, t0, side="right")  # gust row in force at t0
    a = t0
    touchdown = False
    t_out = t_end
    while True:
        b = gust_t[j] if j < gust_t.size and gust_t[j] < t_end else t_end
        wx, wy = gust_w[j, 0], gust_w[j, 1]
        # The 1e-9 slack keeps 0.02 / 0.005 from becoming five substeps by rounding.
        n = max(1, int(math.ceil((b - a) / h_max - 1e-9)))
        h = (b - a) / n
        for k in range(n):
            clipped |= _rk4(y, h, nxt, work, kind, u, wx, wy, phys, limit)
            if y[2] >= 0.0 and nxt[2] <= 0.0:
                s = a + k * h
                tau, c = _locate_ground(y, h, nxt[2], nxt, work, kind, u, wx, wy, phys, limit, s + h)
                clipped |= c
                touchdown, t_out = True, s + tau
                for i in range(6):
                    y[i] = nxt[i]
                break
            for i in range(6):
                y[i] = nxt[i]
        if touchdown or b == t_end:
            break
        a = b
        j += 1
    finite = True
    for i in range(6):
        finite &= math.isfinite(y[i])
    return t_out, y[:3].copy(), y[3:].copy(), touchdown, clipped, finite
