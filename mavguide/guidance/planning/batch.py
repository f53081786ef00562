"""Many landings planned by Algorithm 1 in one compiled call (Monte Carlo, sweeps).

:func:`plan_landings` plans ``K`` cold-started cases with one call into the kernels
(a loop inside one compiled function), so the per-plan Python overhead of
:func:`~mavguide.guidance.planning.algorithm1.plan_landing` is paid once. Each case gets
the same numbers as a separate ``plan_landing`` call (tested), without the
forcing of its last iteration (fly a case with :func:`mavguide.truth.evaluate.evaluate_control`).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavguide.guidance.planning import _chebyshev as _cheb
from mavguide.guidance.planning import _plan
from mavguide.guidance.planning.algorithm1 import (
    STATUS_FAILED,
    PlanOptions,
    kernel_options,
    status_and_message,
)
from mavguide.guidance.planning.linear import cost
from mavguide.model.physics import Environment

__all__ = ["LandingPlans", "plan_landings"]


@dataclass(frozen=True)
class LandingPlans:
    """Result of :func:`plan_landings`: one entry per case.

    The control of case ``k`` is ``a_c(t) = -(a0[k] + a1[k] t)`` for ``0 <= t <= T[k]``.
    A failed case (``status[k] == 2``) has NaN ``T``, ``a0``, ``a1`` and ``cost``.

    Attributes
    ----------
    T, cost : ndarray, shape (K,)
    a0, a1 : ndarray, shape (K, 3)
    iterations, status : ndarray of int, shape (K,)
    messages : tuple of str
    compute_s : ndarray, shape (K,)
        Each case's wall time: its own solve inside the call plus an equal share of
        the call's overhead (they add up to the call's wall time).
    """

    T: np.ndarray
    a0: np.ndarray
    a1: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    messages: tuple[str, ...]
    cost: np.ndarray
    compute_s: np.ndarray

    @property
    def success(self) -> np.ndarray:
        return self.status != STATUS_FAILED

    def __len__(self) -> int:
        return self.T.size


def plan_landings(r0s, v0s, rf, vf, envs: Environment | Sequence[Environment],
                  options: PlanOptions | None = None, t0s=None) -> LandingPlans:
    """Energy-optimal landing plans of ``K`` cases by Algorithm 1, in one compiled call.

    Parameters
    ----------
    r0s, v0s : array_like, shape (K, 3)
        Initial positions and velocities (ENU).
    rf, vf : array_like, shape (3,) or (K, 3)
        Targets (one for all, or one per case).
    envs : Environment or sequence of K Environments
        The perturbation model of each case (one for all, or one per case).
    options : PlanOptions, optional
        Default ``PlanOptions()``.
    t0s : array_like, shape (K,), optional
        Scenario time of each initial state (default 0).

    Returns
    -------
    LandingPlans
    """
    start = time.perf_counter()
    options = PlanOptions() if options is None else options
    r0s = np.atleast_2d(np.asarray(r0s, dtype=float))
    K = r0s.shape[0]
    v0s, rfs, vfs = (np.broadcast_to(np.asarray(x, dtype=float), (K, 3)) for x in (v0s, rf, vf))
    bcs = np.ascontiguousarray(np.stack([r0s, v0s, rfs, vfs], axis=1))
    envs = [envs] * K if isinstance(envs, Environment) else list(envs)
    if len(envs) != K or r0s.shape != (K, 3):
        raise ValueError(f"plan_landings needs K x 3 initial states and K environments "
                         f"(got {r0s.shape} states, {len(envs)} environments)")
    t0s = np.zeros(K) if t0s is None else np.broadcast_to(np.asarray(t0s, dtype=float), (K,)).copy()
    gust_t, gust_t_start = _packed([env.gusts.t for env in envs])
    gust_w, gust_w_start = _packed([env.gusts.w for env in envs])
    phys = np.stack([env.params for env in envs]) if K else np.empty((0, 10))
    codes, T, a, iterations, elapsed = _plan.plan_many(
        bcs, t0s, kernel_options(options), gust_t, gust_t_start, gust_w, gust_w_start, phys, _cheb.tables())
    outcomes = [status_and_message(int(c), float(t)) for c, t in zip(codes, T, strict=True)]
    status = np.array([o[0] for o in outcomes], dtype=np.int64)
    messages = tuple(o[1] for o in outcomes)
    failed = status == STATUS_FAILED
    T = np.where(failed, np.nan, T)
    a = np.where(failed[:, None, None], np.nan, a)
    costs = np.array([cost(T[k], a[k, 0], a[k, 1]) for k in range(K)])
    overhead = (time.perf_counter() - start - float(np.sum(elapsed))) / max(K, 1)
    return LandingPlans(T=T, a0=a[:, 0], a1=a[:, 1], iterations=iterations, status=status,
                        messages=messages, cost=costs, compute_s=elapsed + overhead)


def _packed(arrays: list[np.ndarray]):
    """Concatenated rows and the start of each array (K + 1 offsets)."""
    starts = np.zeros(len(arrays) + 1, dtype=np.int64)
    starts[1:] = np.cumsum([x.shape[0] for x in arrays])
    if not arrays:
        return np.empty(0), starts
    return np.ascontiguousarray(np.concatenate(arrays)), starts
