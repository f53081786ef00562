"""The one true-dynamics integrator: ``r' = v``, ``v' = f(t, r, v) + u(t)``.

``f`` is the full perturbation model (ISA drag, gusts, inverse-square gravity,
:mod:`mavguide.model.perturbation`), ``u`` the thrust of a
:class:`~mavguide.truth.laws.ThrustLaw` after an optional magnitude limit. The
integration restarts at every gust switch (``f`` jumps there), and, unless
``ground=False``, stops at the first downward crossing of ``z = 0``, located by
the shared :func:`~mavguide.truth.ground.locate_ground`.

Methods (:data:`METHODS`, as scipy's ``solve_ivp``):

- ``"rk4"`` (default): classical RK4 with equal substeps of at most
  :data:`SUBSTEP` per gust-constant piece, compiled (:mod:`mavguide.truth._rk4`).
  The right-hand side is smooth inside a piece and its time scales are long (the
  Jacobian of ``f`` has norm ~0.05 /s), so ``h lambda ~ 3e-4`` and the local error
  ``(h lambda)^5 / 120`` is below round-off: what is left is round-off (tests: a
  45 s flight with gusts within ~2e-11 m of DOP853 at rtol 1e-13). Flies the
  vector, hold, coast and linear laws (a plan's control is linear in time).
- ``"dop853"``: scipy's DOP853 at ``rtol = 1e-11`` (options ``rtol``, ``atol``),
  for any law including functions of time; the independent reference.

Used by the plant (:class:`mavguide.truth.dynamics.Dynamics`), the evaluator
(:mod:`mavguide.truth.evaluate`) and the reference closed loop
(:func:`mavguide.guidance.closed_loop.law.fly`).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavguide.model.physics import Environment
from mavguide.truth import _dop853, _rk4
from mavguide.truth.ground import locate_ground
from mavguide.truth.laws import COAST, HOLD, LINEAR, VECTOR, ThrustLaw

__all__ = ["SUBSTEP", "METHODS", "STATUS_END", "STATUS_TOUCHDOWN", "STATUS_FAILED", "TruthResult", "integrate"]

#: Longest RK4 substep (s). Round-off, not truncation, limits the accuracy from
#: 20 ms down; 5 ms leaves a 4^4 = 256-fold margin on the truncation error for
#: slower step rates or faster dynamics, at ~1 us per 20 ms.
SUBSTEP = 5e-3

STATUS_END = 0  # reached the end of the interval
STATUS_TOUCHDOWN = 1  # z = 0 crossed downwards (like solve_ivp's terminal event)
STATUS_FAILED = -1  # the state turned non-finite (e.g. above the ISA model's range)

_MESSAGES = {STATUS_END: "reached the end of the interval", STATUS_TOUCHDOWN: "touchdown (z = 0)"}
_STATUS = {_rk4.S_END: STATUS_END, _rk4.S_CROSSED: STATUS_TOUCHDOWN, _rk4.S_NON_FINITE: STATUS_FAILED}
_KIND_CODES = {VECTOR: _rk4.K_VECTOR, HOLD: _rk4.K_HOLD, COAST: _rk4.K_COAST, LINEAR: _rk4.K_LINEAR}


@dataclass(frozen=True)
class TruthResult:
    """End of an integration: the state at ``t`` (the touchdown instant on touchdown).

    Attributes
    ----------
    t : float
    r, v : ndarray, shape (3,)
        ``r[2]`` is exactly 0 at touchdown.
    status : int
        :data:`STATUS_END`, :data:`STATUS_TOUCHDOWN` or :data:`STATUS_FAILED`.
    clipped : bool
        The thrust limit acted at some point.
    message : str
    samples : ndarray, shape (n, 6) or None
        ``(r, v)`` at the requested ``t_eval`` up to the end (or touchdown).
    """

    t: float
    r: np.ndarray
    v: np.ndarray
    status: int
    clipped: bool
    message: str = ""
    samples: np.ndarray | None = None

    @property
    def touchdown(self) -> bool:
        return self.status == STATUS_TOUCHDOWN

    @property
    def success(self) -> bool:
        return self.status != STATUS_FAILED


def _run_rk4(env: Environment, law: ThrustLaw, t0: float, r0: np.ndarray, v0: np.ndarray, t_end: float,
             limit: float, ground: bool, max_step: float = SUBSTEP):
    """The ``"rk4"`` method: ``(status, t, r, v, clipped, message)``."""
    code = _KIND_CODES.get(law.kind)
    if code is None:
        raise ValueError(f'the "rk4" method flies {", ".join(_KIND_CODES)} laws, not {law.kind!r} (use "dop853")')
    status, t, r, v, clipped, h, row = _rk4.run(
        t0, r0, v0, t_end, code, law.vector, law.rate, law.origin, limit, max_step,
        env.gusts.t, env.gusts.w, env.params, ground)
    if status == _rk4.S_CROSSED:
        wx, wy = env.gusts.w[row]
        args = (code, law.vector, law.rate, law.origin, limit, wx, wy, env.params)
        y_start = np.concatenate([r, v])
        y_end = _rk4.substep(t, y_start, h, *args)
        tau, y = locate_ground(lambda s: _rk4.substep(t, y_start, s, *args), y_start, y_end, h, t + h)
        t, r, v = t + tau, y[:3].copy(), y[3:].copy()
    return status, t, r, v, clipped, "non-finite state" if status == _rk4.S_NON_FINITE else ""


#: Integration methods by name: ``(env, law, t0, r0, v0, t_end, limit, ground, **options)
#: -> (status, t, r, v, clipped, message)``; the options differ per method.
METHODS: dict[str, Callable[..., tuple]] = {"rk4": _run_rk4, "dop853": _dop853.run}


def integrate(env: Environment, law: ThrustLaw, t_span: tuple[float, float], r0, v0,
              thrust_limit: float | None = None, method: str = "rk4", ground: bool = True,
              t_eval=None, **options) -> TruthResult:
    """Integrate the true dynamics of ``env`` under ``law`` over ``t_span`` (scenario time).

    Parameters
    ----------
    env : Environment
        Vehicle and gusts (on the scenario's time axis).
    law : ThrustLaw
    t_span : (float, float)
        Start and end time, ``t_span[0] <= t_span[1]``.
    r0, v0 : array_like, shape (3,)
    thrust_limit : float, optional
        Maximum thrust magnitude (m/s^2); None or 0: unlimited.
    method : {"rk4", "dop853"}
    ground : bool
        Stop at the first downward crossing of ``z = 0``.
    t_eval : array_like, optional
        Increasing times inside ``t_span`` at which to record the state as well
        (the integration restarts there).
    **options
        Of the method: ``max_step`` (rk4), ``rtol``, ``atol`` (dop853).

    Returns
    -------
    TruthResult
    """
    run = METHODS.get(method)
    if run is None:
        raise ValueError(f"unknown integration method {method!r} (choose from {', '.join(METHODS)})")
    t0, t_end = float(t_span[0]), float(t_span[1])
    limit = float(thrust_limit or 0.0)
    r = np.asarray(r0, dtype=float).reshape(3)
    v = np.asarray(v0, dtype=float).reshape(3)
    if t_eval is None:
        code, t, r, v, clipped, message = run(env, law, t0, r, v, t_end, limit, ground, **options)
        samples = None
    else:
        code, t, r, v, clipped, message, samples = _run_sampled(run, env, law, t0, r, v, t_end, limit, ground,
                                                                np.asarray(t_eval, dtype=float), options)
    status = _STATUS[code]
    if status == STATUS_TOUCHDOWN:
        r[2] = 0.0  # the event is z = 0; drop the root finder's ~1e-12 m residue
    return TruthResult(t, r, v, status, bool(clipped), message or _MESSAGES[status], samples)


def _run_sampled(run, env, law, t0, r, v, t_end, limit, ground, times, options):
    """``run`` piece by piece between the sample ``times``; also returns the samples (n, 6)."""
    if times.size and (np.any(np.diff(times) < 0.0) or times[0] < t0 or times[-1] > t_end):
        raise ValueError("t_eval must be increasing and inside t_span")
    samples, clipped, t = [], False, t0
    code, message = _rk4.S_END, ""
    for stop in [*times.tolist(), None]:
        target = t_end if stop is None else stop
        if target > t:
            code, t, r, v, piece_clipped, message = run(env, law, t, r, v, target, limit, ground, **options)
            clipped = clipped or piece_clipped
            if code != _rk4.S_END:
                break
        if stop is not None:
            samples.append(np.concatenate([r, v]))
    return code, t, r, v, clipped, message, np.array(samples).reshape(-1, 6)
