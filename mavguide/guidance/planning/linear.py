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
on time nodes with exact integrals of a piecewise Hermite cubic through them
(default), of its piecewise-linear interpolant, the trapezoidal rule applied twice
(the paper's plain variant, MATLAB-style ``cumtrapz``), or the rectangle rule.
Nodes may repeat: a zero-length segment carries a jump of ``f``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavguide.guidance.planning import _chebyshev as _cheb
from mavguide.guidance.planning import _kernels as _k


@dataclass(frozen=True)
class Forcing:
    """A sampled forcing ``f(t)`` with cumulative integrals at its nodes.

    Build it with :meth:`from_samples` or :meth:`constant` (the shapes, and a spectral
    forcing's degrees, are checked: ValueError). Between nodes ``f``
    is the Hermite cubic of the samples (cubic method), their linear
    interpolant (linear, trapezoid) or constant (rectangle); beyond the last
    node it is held at its last value (a new final time may exceed the old
    one). A doubled node carries a jump.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Non-decreasing nodes, ``t[0] = 0``.
    f, F, Phi : ndarray, shape (K, 3)
        ``f`` at the nodes, ``F = int f`` and ``Phi = int int f`` from 0.
    m : ndarray, shape (K, 3)
        Slopes ``df/dt`` at the nodes (cubic method; zeros otherwise).
    method : str
        The integration rule that produced ``F`` and ``Phi``.
    """

    t: np.ndarray
    f: np.ndarray
    F: np.ndarray
    Phi: np.ndarray
    m: np.ndarray
    method: str = "cubic"

    def __post_init__(self):
        for x in (self.f, self.F, self.Phi, self.m):
            check_samples(self.t, x)
        if self.method not in _k.METHOD_CODES:
            raise ValueError(f"unknown integration method {self.method!r}")
        if self.method == "spectral":
            check_spectral_nodes(self.t)

    @classmethod
    def from_samples(cls, t, f, method: str = "cubic") -> Forcing:
        """Integrate samples ``f`` on nodes ``t``.

        Parameters
        ----------
        t : ndarray, shape (K,)
        f : ndarray, shape (K, 3)
        method : {"cubic", "linear", "trapezoid", "rectangle"}
            ``cubic``: exact integrals of the piecewise Hermite cubic whose node
            slopes come from local quadratics (O(h^4) on smooth pieces; jumps at
            doubled nodes are respected). ``linear``: exact integrals of the
            piecewise-linear interpolant (O(h^2)).
            ``trapezoid``: the trapezoidal rule applied twice (MATLAB's
            ``cumtrapz`` of ``cumtrapz``). ``rectangle``: exact integrals of the
            piecewise-constant (left value) interpolant, the rectangle rule.
        """
        if method not in _k.METHOD_CODES:
            raise ValueError(f"unknown integration method {method!r}")
        t = np.ascontiguousarray(t, dtype=float)
        f = np.ascontiguousarray(f, dtype=float)
        check_samples(t, f)
        code = _k.METHOD_CODES[method]
        m = _k.node_slopes(t, f) if code == _k.CUBIC else np.zeros_like(f)
        F, Phi = _k.integrate(t, f, m, code)
        return cls(t, f, F, Phi, m, method)

    @classmethod
    def constant(cls, f0) -> Forcing:
        """A constant forcing (the autonomous problem)."""
        f0 = np.asarray(f0, dtype=float).reshape(1, 3)
        return cls(np.zeros(1), f0, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))

    @property
    def arrays(self):
        """``(t, f, F, Phi, m, method_code)``, the kernels' form."""
        return self.t, self.f, self.F, self.Phi, self.m, _k.METHOD_CODES[self.method]

    def at(self, t):
        """``f(t), F(t), Phi(t)`` for times ``t`` (each of shape ``t.shape + (3,)``)."""
        t = np.asarray(t, dtype=float)
        f, F, Phi = _k.forcing_at(*self.arrays, np.ascontiguousarray(t.reshape(-1)))
        shape = t.shape + (3,)
        return f.reshape(shape), F.reshape(shape), Phi.reshape(shape)

    def at_time(self, T: float):
        """``f, F, Phi`` and ``df/dt`` at one time ``T`` (four arrays of shape (3,))."""
        out = np.empty((4, 3))
        _k.forcing_at_time(*self.arrays, float(T), out)
        return out[0], out[1], out[2], out[3]


def check_samples(t, f) -> None:
    """Raise ValueError unless ``t`` holds K >= 1 nodes and ``f`` is (K, 3): what the kernels index."""
    if np.ndim(t) != 1 or np.shape(t)[0] < 1 or np.shape(f) != (np.shape(t)[0], 3):
        raise ValueError(f"a forcing needs K >= 1 nodes and (K, 3) samples (got {np.shape(t)} and {np.shape(f)})")


def check_spectral_nodes(t) -> None:
    """Raise ValueError unless every piece of spectral nodes ``t`` (a run of strictly increasing
    nodes) has at most ``MAX_NODES + 1`` nodes: the kernels' tables and buffers hold no higher degree."""
    t = np.asarray(t, dtype=float)
    breaks = np.flatnonzero(~(t[1:] > t[:-1])) + 1
    longest = int(np.max(np.diff(np.concatenate([[0], breaks, [t.size]])))) if t.size else 0
    if longest > _cheb.MAX_NODES + 1:
        raise ValueError(f"a spectral piece has at most {_cheb.MAX_NODES + 1} nodes (degree {_cheb.MAX_NODES}); "
                         f"got a run of {longest} increasing nodes")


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


def final_hamiltonian(T, vf, a0, a1, f_T) -> float:
    """``H(T)`` of the free-final-time problem; zero at the optimal ``T``."""
    lam = a0 + a1 * T
    return float(-0.5 * lam @ lam - a1 @ vf + lam @ f_T)


def cost(T, a0, a1) -> float:
    """Energy cost ``J = 1/2 int_0^T |a0 + a1 t|^2 dt``."""
    return float(_k.cost(float(T), *_vectors(a0, a1)))


def hamiltonian_and_slope(T, r0, v0, rf, vf, forcing: Forcing):
    """``H(T)`` and its exact derivative ``dH/dT`` for the non-autonomous problem."""
    return _k.hamiltonian_and_slope(float(T), *_vectors(r0, v0, rf, vf), *forcing.arrays)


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
        raise ValueError("non-finite boundary condition or perturbation"
                         " (f is not finite: outside the model's altitude range?)")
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
    T, found = _k.solve_time(*_vectors(r0, v0, rf, vf), *forcing.arrays, float(T_guess), rtol, max_steps)
    return float(T), bool(found)


def linear_trajectory(t, r0, v0, a0, a1, forcing: Forcing):
    """Position and velocity ``(r(t), v(t))`` of the linear solution, shapes ``(n, 3)``."""
    times = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=float)))
    return _k.trajectory_at(times, *_vectors(r0, v0, a0, a1), *forcing.arrays)


def _vectors(*vectors):
    return tuple(np.ascontiguousarray(x, dtype=float).reshape(3) for x in vectors)
