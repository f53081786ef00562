"""Closed-form energy-optimal solutions of the linear landing problems (Sec. 2).

Dynamics ``r'' = f(t) + a_c`` with the energy cost ``J = 1/2 int |a_c|^2 dt``.
Pontryagin gives the control ``a_c(t) = -lambda_v(t) = -(a0 + a1 t)``, and with
``F(t) = int_0^t f`` and ``Phi(t) = int_0^t F`` the state is

    v(t) = v0 + F(t) - a0 t - a1 t^2 / 2
    r(t) = r0 + v0 t + Phi(t) - a0 t^2 / 2 - a1 t^3 / 6.

The final conditions ``r(T) = r_f``, ``v(T) = v_f`` fix ``a0`` and ``a1`` (Eq. 26,
re-derived in :func:`coefficients`). The optimal final time is a zero of the
free-final-time Hamiltonian at ``T`` (the costate of time vanishes there):

    H(T) = -|lambda(T)|^2 / 2 - a1 . v_f + lambda(T) . f(T),   lambda(T) = a0 + a1 T,

which equals ``dJ/dT`` (tests check this against finite differences of J).
For constant ``f`` the condition ``2 T^4 H = 0`` is the quartic of Eq. 18,

    |f|^2 T^4 - 4 (|v0|^2 + v0.vf + |vf|^2) T^2 - 24 dr.(v0 + vf) T - 36 |dr|^2 = 0,

with ``dr = r0 - r_f`` (derived in ``docs/derivations.md`` and tested).

The forcing ``f(t)`` of the non-autonomous problem is a :class:`Forcing`: samples
on time nodes with exact integrals of its piecewise-linear interpolant (default),
the trapezoidal rule applied twice (the paper's plain variant, MATLAB-style
``cumtrapz``), or the rectangle rule. Nodes may repeat: a zero-length segment carries a jump of ``f``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Forcing:
    """A sampled forcing ``f(t)`` with cumulative integrals at its nodes.

    Build it with :meth:`from_samples` or :meth:`constant`. Between nodes ``f``
    is the linear interpolant of the samples (constant for the rectangle rule);
    beyond the last node it is held at its last value (a new final time may
    exceed the old one).

    Attributes
    ----------
    t : ndarray, shape (K,)
        Non-decreasing nodes, ``t[0] = 0``.
    f, F, Phi : ndarray, shape (K, 3)
        ``f`` at the nodes, ``F = int f`` and ``Phi = int int f`` from 0.
    method : str
        The integration rule that produced ``F`` and ``Phi``.
    """

    t: np.ndarray
    f: np.ndarray
    F: np.ndarray
    Phi: np.ndarray
    method: str = "linear"

    @classmethod
    def from_samples(cls, t, f, method: str = "linear") -> "Forcing":
        """Integrate samples ``f`` on nodes ``t``.

        Parameters
        ----------
        t : ndarray, shape (K,)
        f : ndarray, shape (K, 3)
        method : {"linear", "trapezoid", "rectangle"}
            ``linear``: exact integrals of the piecewise-linear interpolant.
            ``trapezoid``: the trapezoidal rule applied twice (MATLAB's
            ``cumtrapz`` of ``cumtrapz``). ``rectangle``: exact integrals of the
            piecewise-constant (left value) interpolant, the rectangle rule.
        """
        t = np.asarray(t, dtype=float)
        f = np.asarray(f, dtype=float)
        h = np.diff(t)[:, None]
        f_lo, f_hi = f[:-1], f[1:]
        F = np.empty_like(f)
        Phi = np.empty_like(f)
        F[0] = 0.0
        Phi[0] = 0.0
        if method == "rectangle":
            np.cumsum(h * f_lo, axis=0, out=F[1:])
            np.cumsum(h * (F[:-1] + 0.5 * h * f_lo), axis=0, out=Phi[1:])
        elif method == "linear":
            np.cumsum(0.5 * h * (f_lo + f_hi), axis=0, out=F[1:])
            np.cumsum(h * (F[:-1] + (h / 6.0) * (f_lo + f_lo + f_hi)), axis=0, out=Phi[1:])
        elif method == "trapezoid":
            np.cumsum(0.5 * h * (f_lo + f_hi), axis=0, out=F[1:])
            np.cumsum(0.5 * h * (F[:-1] + F[1:]), axis=0, out=Phi[1:])
        else:
            raise ValueError(f"unknown integration method {method!r}")
        return cls(t, f, F, Phi, method)

    @classmethod
    def constant(cls, f0) -> "Forcing":
        """A constant forcing (the autonomous problem)."""
        f0 = np.asarray(f0, dtype=float).reshape(1, 3)
        return cls(np.zeros(1), f0, np.zeros((1, 3)), np.zeros((1, 3)))

    def _segments(self, t):
        """Segment index of each time and the slope of ``f`` on it (0 past the end)."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1)
        if self.method == "rectangle" or self.t.size == 1:
            return k, np.zeros(np.shape(k) + (3,))
        k_hi = np.minimum(k + 1, self.t.size - 1)
        h = (self.t[k_hi] - self.t[k])[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(h > 0.0, (self.f[k_hi] - self.f[k]) / h, 0.0)
        return k, slope

    def at(self, t):
        """``f(t), F(t), Phi(t)`` for times ``t`` (scalar or array; shapes ``t.shape + (3,)``)."""
        t = np.asarray(t, dtype=float)
        k, slope = self._segments(t)
        s = (t - self.t[k])[..., None]
        f_k = self.f[k]
        f = f_k + slope * s
        F = self.F[k] + s * (f_k + 0.5 * slope * s)
        Phi = self.Phi[k] + s * (self.F[k] + s * (0.5 * f_k + slope * s / 6.0))
        return f, F, Phi

    def at_time(self, T: float):
        """``f, F, Phi`` and ``df/dt`` at one time ``T`` (the root finder's fast path)."""
        last = self.t.size - 1
        k = min(max(int(np.searchsorted(self.t, T, side="right")) - 1, 0), last)
        h = self.t[k + 1] - self.t[k] if k < last else 0.0
        if self.method == "rectangle" or h <= 0.0:
            slope = np.zeros(3)
        else:
            slope = (self.f[k + 1] - self.f[k]) / h
        s = T - self.t[k]
        f_k = self.f[k]
        f = f_k + slope * s
        F = self.F[k] + s * (f_k + 0.5 * slope * s)
        Phi = self.Phi[k] + s * (self.F[k] + s * (0.5 * f_k + slope * s / 6.0))
        return f, F, Phi, slope


def coefficients(T, r0, v0, rf, vf, F_T, Phi_T):
    """Costate coefficients ``(a0, a1)`` that meet ``r(T) = r_f``, ``v(T) = v_f``.

    Solves ``a0 T + a1 T^2/2 = v0 - v_f + F(T)`` and
    ``a0 T^2/2 + a1 T^3/6 = r0 - r_f + v0 T + Phi(T)`` in closed form.
    """
    Bv = v0 - vf + F_T
    Br = r0 - rf + v0 * T + Phi_T
    a0 = 6.0 * Br / T**2 - 2.0 * Bv / T
    a1 = 6.0 * Bv / T**2 - 12.0 * Br / T**3
    return a0, a1


def _coefficient_rates(T, v0, F_T, f_T, Bv, Br):
    """``d a0/dT`` and ``d a1/dT`` (``dBv/dT = f(T)``, ``dBr/dT = v0 + F(T)``)."""
    dBv, dBr = f_T, v0 + F_T
    da0 = 6.0 * dBr / T**2 - 12.0 * Br / T**3 - 2.0 * dBv / T + 2.0 * Bv / T**2
    da1 = 6.0 * dBv / T**2 - 12.0 * Bv / T**3 - 12.0 * dBr / T**3 + 36.0 * Br / T**4
    return da0, da1


def final_hamiltonian(T, vf, a0, a1, f_T) -> float:
    """``H(T)`` of the free-final-time problem; zero at the optimal ``T``."""
    lam = a0 + a1 * T
    return float(-0.5 * lam @ lam - a1 @ vf + lam @ f_T)


def cost(T, a0, a1) -> float:
    """Energy cost ``J = 1/2 int_0^T |a0 + a1 t|^2 dt``."""
    return float(0.5 * (a0 @ a0 * T + a0 @ a1 * T**2 + a1 @ a1 * T**3 / 3.0))


def hamiltonian_and_slope(T, r0, v0, rf, vf, forcing: Forcing):
    """``H(T)`` and ``dH/dT`` for the non-autonomous problem with ``forcing``."""
    f_T, F_T, Phi_T, slope_T = forcing.at_time(T)
    Bv = v0 - vf + F_T
    Br = r0 - rf + v0 * T + Phi_T
    a0 = 6.0 * Br / T**2 - 2.0 * Bv / T
    a1 = 6.0 * Bv / T**2 - 12.0 * Br / T**3
    da0, da1 = _coefficient_rates(T, v0, F_T, f_T, Bv, Br)
    lam = a0 + a1 * T
    dlam = da0 + da1 * T + a1
    H = -0.5 * lam @ lam - a1 @ vf + lam @ f_T
    dH = -lam @ dlam - da1 @ vf + dlam @ f_T + lam @ slope_T
    return float(H), float(dH)


def autonomous_quartic(r0, v0, rf, vf, f) -> np.ndarray:
    """Coefficients (highest power first) of the optimal-time quartic for constant ``f``."""
    dr = r0 - rf
    return np.array([
        f @ f,
        0.0,
        -4.0 * (v0 @ v0 + v0 @ vf + vf @ vf),
        -24.0 * dr @ (v0 + vf),
        -36.0 * dr @ dr,
    ])


def autonomous_time(r0, v0, rf, vf, f) -> float:
    """``T_a``: the positive real root of the quartic with the least cost (Eq. 31).

    Raises
    ------
    ValueError
        If the quartic has no positive real root (e.g. ``f = 0`` with a target
        that can be reached ever more cheaply by waiting longer).
    """
    r0, v0, rf, vf, f = (np.asarray(x, dtype=float) for x in (r0, v0, rf, vf, f))
    if not all(np.all(np.isfinite(x)) for x in (r0, v0, rf, vf, f)):
        raise ValueError("non-finite boundary condition or perturbation (f is not finite: outside the model's altitude range?)")
    roots = np.roots(autonomous_quartic(r0, v0, rf, vf, f))
    scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
    real = roots[np.abs(roots.imag) <= 1e-9 * scale].real
    positive = real[real > 0.0]
    if positive.size == 0:
        raise ValueError("no positive optimal time: the autonomous problem has no minimum")
    candidates = [_polish_quartic_root(r0, v0, rf, vf, f, T) for T in positive]
    costs = [cost(T, *coefficients(T, r0, v0, rf, vf, f * T, 0.5 * f * T * T)) for T in candidates]
    return float(candidates[int(np.argmin(costs))])


def _polish_quartic_root(r0, v0, rf, vf, f, T: float) -> float:
    """Two Newton steps on the quartic: np.roots' eigenvalues lose a few digits."""
    p = autonomous_quartic(r0, v0, rf, vf, f)
    dp = np.polyder(p)
    for _ in range(2):
        step = np.polyval(p, T) / np.polyval(dp, T)
        if np.isfinite(step):
            T -= step
    return float(T)


def solve_nonautonomous_time(r0, v0, rf, vf, forcing: Forcing, T_guess: float,
                             rtol: float = 1e-13, max_steps: int = 50):
    """``T_n``: the zero of ``H(T)`` nearest ``T_guess`` (Eq. 32).

    Newton's method on the exact ``dH/dT`` of the interpolated forcing, with
    steps limited to 20 % of ``T`` and a bisection fallback once a sign change
    is bracketed, so a jump of ``f`` (zero-length segment) cannot make it cycle.

    Returns
    -------
    T : float
    converged : bool
    """
    T = float(T_guess)
    below = above = None  # latest times with H < 0 and H > 0: a bracket once both are known
    for _ in range(max_steps):
        H, dH = hamiltonian_and_slope(T, r0, v0, rf, vf, forcing)
        if H == 0.0:
            return T, True
        if H < 0.0:
            below = T
        else:
            above = T
        step = -H / dH if dH != 0.0 and np.isfinite(dH) else np.inf
        step = float(np.clip(step, -0.2 * T, 0.2 * T))
        T_new = T + step
        if below is not None and above is not None and not (min(below, above) < T_new < max(below, above)):
            T_new = 0.5 * (below + above)
        if abs(T_new - T) <= rtol * T:
            return T_new, True
        T = T_new
    return T, False


def linear_trajectory(t, r0, v0, a0, a1, forcing: Forcing):
    """Position and velocity ``(r(t), v(t))`` of the linear solution, shapes ``(n, 3)``."""
    t = np.asarray(t, dtype=float)
    _, F, Phi = forcing.at(t)
    tt = t[:, None]
    v = v0 + F - tt * (a0 + 0.5 * a1 * tt)
    r = r0 + v0 * tt + Phi - tt * tt * (0.5 * a0 + a1 * tt / 6.0)
    return r, v


def linear_trajectory_at_nodes(r0, v0, a0, a1, forcing: Forcing, basis=None):
    """:func:`linear_trajectory` at the forcing's own nodes (no interpolation needed).

    ``basis`` is ``trajectory_basis(forcing.t)``, cached by callers that reuse nodes.
    """
    basis_r, basis_v = trajectory_basis(forcing.t) if basis is None else basis
    r = forcing.Phi + basis_r @ np.stack([r0, v0, a0, a1])
    v = forcing.F + basis_v @ np.stack([v0, a0, a1])
    return r, v


def trajectory_basis(t):
    """Matrices with ``r = Phi + B_r [r0; v0; a0; a1]`` and ``v = F + B_v [v0; a0; a1]``."""
    t = np.asarray(t, dtype=float)
    one = np.ones_like(t)
    basis_r = np.column_stack([one, t, -0.5 * t * t, -t * t * t / 6.0])
    basis_v = np.column_stack([one, -t, -0.5 * t * t])
    return basis_r, basis_v
