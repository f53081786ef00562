"""The touchdown locator, shared by every integration method.

An integrator that sees ``z >= 0`` at the start of one of its steps and
``z <= 0`` at its end hands that step to :func:`locate_ground` with a function
giving the state at any offset inside it: the RK4 method re-integrates a
shorter RK4 step (the located state is as accurate as any other RK4 step, no
interpolant), the DOP853 method evaluates its 7th-order dense output.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["locate_ground"]

#: Root-finder limit; bisection alone needs ~55 halvings to go from one substep to
#: one ulp, the safeguarded Newton iteration takes 2..4.
MAX_ITERATIONS = 100
_EPS = float(np.finfo(float).eps)


def locate_ground(state_at: Callable[[float], np.ndarray], y_start: np.ndarray, y_end: np.ndarray,
                  h: float, t_scale: float) -> tuple[float, np.ndarray]:
    """Offset ``tau`` in ``[0, h]`` at which ``z`` of ``state_at(tau)`` is zero, and that state.

    Safeguarded Newton on ``g(tau) = z(state_at(tau))``, from the secant guess:
    ``g'(tau)`` is the state's ``v_z`` (up to the method's error), so Newton
    converges in a few iterations; the bracket and bisection keep it safe for a
    grazing touchdown. Stops at a time resolution of a few ulp of ``t_scale``
    (the absolute time of the step's end).

    Parameters
    ----------
    state_at : callable
        ``state_at(tau) -> ndarray (6,)``, the state ``(r, v)`` at offset ``tau``.
    y_start, y_end : ndarray, shape (6,)
        The states at offsets 0 and ``h``; ``z(0) >= 0 >= z(h)``.
    h : float
        Length of the step.
    t_scale : float
    """
    if y_start[2] == 0.0:
        return 0.0, np.array(y_start, dtype=float)
    lo, hi = 0.0, h
    tau = h * y_start[2] / (y_start[2] - y_end[2])
    tol = 4.0 * _EPS * max(abs(t_scale), h)
    for _ in range(MAX_ITERATIONS):
        y = state_at(tau)
        g = y[2]
        if g == 0.0:
            return tau, y
        if g > 0.0:
            lo = tau
        else:
            hi = tau
        new = tau - g / y[5] if y[5] < 0.0 else -1.0
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        done = abs(new - tau) <= tol or hi - lo <= tol
        tau = new
        if done:
            break
    return tau, state_at(tau)
