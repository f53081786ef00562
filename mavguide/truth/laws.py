"""Thrust laws the true-dynamics integrator flies, and the thrust limit.

A law gives the thrust ``u`` (specific force, ENU, m/s^2) at every instant of an
integration: a constant vector (the plant's zero-order hold), the velocity hold
``u = -f``, no thrust, a control linear in time (a plan ``a_c = -(a0 + a1 t)``), or
any function of time (DOP853 only: e.g. a reference solution).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["VECTOR", "HOLD", "COAST", "LINEAR", "FUNCTION", "KINDS", "ThrustLaw", "clip_thrust"]

VECTOR = "vector"  # a constant thrust vector (the offboard setpoint, zero-order hold)
HOLD = "hold"  # thrust that cancels f, so the velocity is held (hold mode, failsafe)
COAST = "coast"  # no thrust (force-disarmed in flight)
LINEAR = "linear"  # u(t) = vector + rate (t - origin), e.g. a plan's control
FUNCTION = "function"  # u(t) = function(t - origin), any callable (DOP853 only)
KINDS = (VECTOR, HOLD, COAST, LINEAR, FUNCTION)


def _zeros() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class ThrustLaw:
    """The thrust commanded over an integration.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    vector : ndarray, shape (3,)
        The constant thrust of ``"vector"``, the value at ``origin`` of ``"linear"``.
    rate : ndarray, shape (3,)
        ``du/dt`` of ``"linear"`` (m/s^3).
    origin : float
        Scenario time at which the clock of ``"linear"`` and ``"function"`` reads 0.
    function : callable, optional
        ``function(s) -> ndarray (3,)`` of ``"function"``, ``s = t - origin``.
    """

    kind: str = COAST
    vector: np.ndarray = field(default_factory=_zeros)
    rate: np.ndarray = field(default_factory=_zeros)
    origin: float = 0.0
    function: Callable | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown thrust law {self.kind!r}")
        if (self.kind == FUNCTION) != (self.function is not None):
            raise ValueError('a "function" thrust law needs a function, and only it takes one')
        object.__setattr__(self, "vector", np.asarray(self.vector, dtype=float).reshape(3))
        object.__setattr__(self, "rate", np.asarray(self.rate, dtype=float).reshape(3))

    @classmethod
    def linear(cls, u0, u1, origin: float = 0.0) -> ThrustLaw:
        """``u(t) = u0 + u1 (t - origin)``."""
        return cls(LINEAR, u0, u1, float(origin))

    @classmethod
    def of(cls, function: Callable, origin: float = 0.0) -> ThrustLaw:
        """``u(t) = function(t - origin)``."""
        return cls(FUNCTION, origin=float(origin), function=function)

    def unclipped(self, t: float, f: np.ndarray | None) -> np.ndarray:
        """The commanded thrust at time ``t`` where the perturbation is ``f``, before the limit.

        Only ``"hold"`` reads ``f``; the other laws take None.
        """
        if self.kind == VECTOR:
            return self.vector
        if self.kind == HOLD:
            assert f is not None, "a hold law needs the perturbation f"
            return -f
        if self.kind == LINEAR:
            return self.vector + self.rate * (t - self.origin)
        if self.kind == FUNCTION:
            assert self.function is not None  # __post_init__: a function law has one
            return np.asarray(self.function(t - self.origin), dtype=float)
        return np.zeros(3)


def clip_thrust(u: np.ndarray, limit: float | None) -> tuple[np.ndarray, bool]:
    """Scale ``u`` down to the magnitude ``limit`` (None or 0: no limit)."""
    if not limit:
        return u, False
    norm = float(np.linalg.norm(u))
    if norm <= limit:
        return u, False
    return u * (limit / norm), True
