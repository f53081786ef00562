"""The state estimator's steps, compiled on plain numbers (no I/O, no state).

The filter (:mod:`mavguide.guidance.closed_loop.estimator`) runs these at every measurement: over
pieces of at most its ``max_step``, the mean of ``x = (r, v, d, s)`` by Heun's rule with the
model's ``f`` and the covariance through the transition ``Phi`` of the linearised model; then, source
by source, the update by a measurement of some of ``x``'s parts. The steps take the gust as numbers
(the caller looks it up in the profile), and ``phys`` as :func:`mavguide.model.physics.physics_params`
packs it.
"""
from __future__ import annotations

import numpy as np

from mavguide.model.jit import jit
from mavguide.model.perturbation import jacobians, perturbation

__all__ = ["N", "mean_step", "covariance_step", "update_step", "warm_up"]

N = 10  # (r, v, d, s)


@jit
def mean_step(x, h, a, w0, w1, phys):
    """``x`` advanced by ``h`` under the thrust ``a`` (scaled by ``1 + s``) and the disturbance ``d``:
    Heun's rule with the gust ``w0`` at the piece's start and ``w1`` at its end."""
    push = (1.0 + x[9]) * a + x[6:9]
    r, v = x[:3], x[3:6]
    acc0 = np.array(perturbation(r[2], v[0], v[1], v[2], w0[0], w0[1], phys)) + push
    v1 = v + h * acc0
    r1 = r + h * v + 0.5 * h * h * acc0
    acc1 = np.array(perturbation(r1[2], v1[0], v1[1], v1[2], w1[0], w1[1], phys)) + push
    out = x.copy()
    out[:3] = r + h * v + h * h * (acc0 / 3.0 + acc1 / 6.0)
    out[3:6] = v + 0.5 * h * (acc0 + acc1)
    return out


@jit
def covariance_step(x, P, h, a, w, Q, phys):
    """``Phi P Phi^T + Q`` over ``h``: ``Phi = I + A h + (A h)^2 / 2 + (A h)^3 / 6`` of the model
    linearised at ``x`` (gust ``w``), with ``d r / dt = v``, ``d v / dt = f + (1 + s) a + d``."""
    dfdr, dfdv = jacobians(x[2], x[3], x[4], x[5], w[0], w[1], phys)
    A = np.zeros((N, N))
    for i in range(3):
        A[i, 3 + i] = 1.0
        A[3 + i, 6 + i] = 1.0
        A[3 + i, 9] = a[i]
        for j in range(3):
            A[3 + i, j] = dfdr[i, j]
            A[3 + i, 3 + j] = dfdv[i, j]
    Ah = A * h
    Ah2 = Ah @ Ah
    Phi = np.eye(N) + Ah + Ah2 / 2.0 + Ah2 @ Ah / 6.0
    return Phi @ P @ Phi.T + Q


@jit
def update_step(x, P, parts, z, noise):
    """The update by ``z``, a measurement of ``x[parts]`` with white noise of variance ``noise``:
    ``(nis, x, P)``, the normalised innovation squared (the caller's gate) and the updated mean and
    covariance (the Joseph form, which keeps ``P`` symmetric and positive)."""
    m = parts.size
    H = np.zeros((m, N))
    for i in range(m):
        H[i, parts[i]] = 1.0
    R = noise * np.eye(m)
    innovation = z - H @ x
    S = H @ P @ H.T + R
    nis = innovation @ np.linalg.solve(S, innovation)
    K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S and P symmetric)
    IKH = np.eye(N) - K @ H
    return nis, x + K @ innovation, IKH @ P @ IKH.T + K @ R @ K.T


def warm_up(phys: np.ndarray) -> None:
    """Load (or compile, the first time) the three steps, with the argument types the filter passes
    (the process noise is read-only: :func:`~mavguide.guidance.closed_loop.estimator.walk_noise` is
    cached), so a flight's first measurement does not wait for them. ``phys`` as the flight's."""
    x, P, Q = np.zeros(N), np.eye(N), np.eye(N)
    x[2] = 100.0
    Q.flags.writeable = False
    mean_step(x, 0.02, np.zeros(3), np.zeros(2), np.zeros(2), phys)
    covariance_step(x, P, 0.02, np.zeros(3), np.zeros(2), Q, phys)
    update_step(x, P, np.array([0, 1]), np.zeros(2), 1.0)
