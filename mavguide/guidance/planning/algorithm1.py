"""Algorithm 1 of the paper: iterate the closed-form linear solutions (Sec. 3).

Start from the autonomous solution with the constant forcing ``f(0, r0, v0)``;
then, ``N - 1`` times, sample ``f`` along the previous trajectory on time nodes,
solve the non-autonomous linear problem with that sampled forcing (optimal time
``T_n`` near the previous one, then ``a0``, ``a1``), and repeat.

Beyond the paper's pseudocode (all on by default, all optional):

- a stopping tolerance: stop once ``T`` and the control coefficients change by
  less than ``tol`` (relative) from one iteration to the next;
- spectral integration (the default, ``integration="spectral"``): instead of ``M``
  uniform nodes, Chebyshev-Lobatto nodes on each piece between the known gust
  switches, as many as the piece's length and a nested error estimate ask for
  (tens instead of a thousand), with integrals exact for each piece's
  interpolating polynomial, and Anderson acceleration of the iteration
  (``docs/derivations.md``);
- or, on ``M`` nodes, integration exact for a piecewise cubic through the
  samples (``"cubic"``, fourth order in the node spacing; the paper's plain variant
  integrates with the trapezoidal rule twice, second order; ``linear`` is also
  offered), with time nodes at the gust switch times, doubled so that the jump of
  ``f`` sits on a zero-length segment instead of being smeared over one interval;

``PlanOptions.paper()`` selects the paper's plain variant (fixed N, M uniform
nodes, trapezoidal rule) for the reproduction of Section 5.

A plan is one call into compiled code (:mod:`mavguide.guidance.planning._plan`: the first
step, or the shifted warm start, then the iterations of
:mod:`mavguide.guidance.planning._kernels`); :mod:`mavguide.guidance.planning.batch` plans many cases
in one call. The nodes
are rebuilt only when ``T`` leaves them; while ``T`` stays within the last node
spacing the previous trajectory is read off the forcing's integrals at the
nodes directly, without interpolation.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from mavguide.defaults import PLAN_INTEGRATION, PLAN_INTEGRATION_METHODS
from mavguide.guidance.planning import _chebyshev as _cheb
from mavguide.guidance.planning import _kernels as _k
from mavguide.guidance.planning import _pieces, _plan
from mavguide.guidance.planning.linear import (
    Forcing,
    check_samples,
    check_spectral_nodes,
    linear_trajectory,
)
from mavguide.model.physics import Environment

_METHOD_NAMES = {code: name for name, code in _k.METHOD_CODES.items()}
STATUS_CONVERGED = 0  # the stopping tolerance was met
STATUS_ITERATION_LIMIT = 1  # ran the N iterations (the paper's normal end)
STATUS_FAILED = 2  # no optimal time, or non-finite numbers

_NON_FINITE_F = "the perturbation model is not finite along the trajectory (outside its altitude range?)"
_KERNEL_STATUS = {
    _k.K_CONVERGED: (STATUS_CONVERGED, "converged: T and coefficients changed less than tol"),
    _k.K_ITERATION_LIMIT: (STATUS_ITERATION_LIMIT, "ran the N iterations"),
    _k.K_NO_ROOT: (STATUS_FAILED, "no optimal time near the previous one"),
    _k.K_NON_FINITE_F: (STATUS_FAILED, _NON_FINITE_F),
    _k.K_DIVERGED: (STATUS_FAILED, "non-finite plan (diverged)"),
    _plan.K_NO_AUTONOMOUS_TIME: (STATUS_FAILED, "no positive optimal time: the autonomous problem has no minimum"),
    _plan.K_NON_FINITE_START: (STATUS_FAILED, "non-finite boundary condition or perturbation"
                               " (f is not finite: outside the model's altitude range?)"),
}


@dataclass(frozen=True)
class PlanOptions:
    """Settings of Algorithm 1.

    Parameters
    ----------
    N : int
        Number of linear solutions, the autonomous first one included (the
        paper's N). ``N <= 1`` returns the autonomous step alone.
    M : int
        Number of uniform time nodes on ``[0, T]`` (>= 2); unused by the spectral
        method, which chooses its nodes per piece.
    tol : float or None
        Relative change of ``T`` and of the control below which to stop early;
        ``None`` always runs the N iterations.
    integration : {"cubic", "spectral", "linear", "trapezoid", "rectangle"}
        How the samples of ``f`` are integrated (see :meth:`Forcing.from_samples`;
        ``spectral``: :func:`spectral_forcing` on Chebyshev-Lobatto pieces).
    switch_nodes : bool
        Put doubled nodes at the gust switch times inside ``(0, T)`` (required by
        the spectral method, whose pieces end there).
    """

    N: int = 50
    M: int = 1000
    tol: float | None = 1e-10
    integration: str = PLAN_INTEGRATION
    switch_nodes: bool = True

    def __post_init__(self):
        if self.M < 2:
            raise ValueError(f"M must be at least 2 (got {self.M})")
        if self.N < 0:
            raise ValueError(f"N must be >= 0 (got {self.N})")
        if self.integration not in PLAN_INTEGRATION_METHODS:
            raise ValueError(f"integration must be one of {', '.join(PLAN_INTEGRATION_METHODS)}")
        if self.integration == "spectral" and not self.switch_nodes:
            raise ValueError("spectral integration works on the pieces between gust switches: "
                             "it needs switch_nodes")
        if self.tol is not None and not self.tol > 0.0:
            raise ValueError(f"tol must be positive (got {self.tol})")

    @classmethod
    def paper(cls, N: int = 50, M: int = 1000) -> PlanOptions:
        """The paper's plain variant: fixed N, uniform nodes, trapezoidal rule."""
        return cls(N=N, M=M, tol=None, integration="trapezoid", switch_nodes=False)


@dataclass
class Plan:
    """Result of :func:`plan_landing`.

    The control is ``a_c(t) = -(a0 + a1 t)`` for ``0 <= t <= T`` (plan time;
    scenario time ``t0 + t``), ENU.

    Attributes
    ----------
    T : float
        Final time (s).
    a0, a1 : ndarray, shape (3,)
        Costate coefficients.
    iterations : int
        Linear solutions computed (the autonomous one included).
    T_history, change_history : ndarray
        ``T`` after each iteration and the relative change it made.
    cost : float
        Energy cost ``1/2 int |a_c|^2 dt`` of the plan (m^2/s^3).
    compute_s : float
        Wall time of the solve.
    status : int
        0 converged to ``tol``, 1 ran N iterations, 2 failed.
    message : str
    forcing : Forcing
        The sampled forcing of the last linear solution (to predict the trajectory).
    """

    T: float
    a0: np.ndarray
    a1: np.ndarray
    iterations: int
    T_history: np.ndarray
    change_history: np.ndarray
    cost: float
    compute_s: float
    status: int
    message: str
    forcing: Forcing = field(repr=False)
    r0: np.ndarray = field(repr=False)
    v0: np.ndarray = field(repr=False)
    t0: float = 0.0

    @property
    def success(self) -> bool:
        return self.status in (STATUS_CONVERGED, STATUS_ITERATION_LIMIT)

    def control(self, t) -> np.ndarray:
        """``a_c(t) = -(a0 + a1 t)``, plan time ``t`` (scalar or array)."""
        t = np.asarray(t, dtype=float)
        return -(self.a0 + self.a1 * t[..., None])

    def predicted_state(self, t):
        """``(r(t), v(t))`` of the last linear solution, plan time ``t`` (array)."""
        return linear_trajectory(np.atleast_1d(t), self.r0, self.v0, self.a0, self.a1, self.forcing)


def plan_landing(
    r0,
    v0,
    rf,
    vf,
    env: Environment,
    options: PlanOptions = PlanOptions(),
    t0: float = 0.0,
    warm_start: Plan | None = None,
) -> Plan:
    """Energy-optimal landing plan by Algorithm 1.

    Parameters
    ----------
    r0, v0 : array_like, shape (3,)
        Initial position and velocity (ENU, m and m/s).
    rf, vf : array_like, shape (3,)
        Target position and velocity.
    env : Environment
        The perturbation model ``f(t, r, v)`` the guidance believes in.
    options : PlanOptions
    t0 : float
        Scenario time of the initial state: ``f`` is evaluated at ``t0 + t``.
    warm_start : Plan, optional
        A previous plan (e.g. the last replan); its forcing, shifted to ``t0``,
        and its remaining time replace the autonomous first step.

    Returns
    -------
    Plan
    """
    start = time.perf_counter()
    bc = _boundary_conditions(r0, v0, rf, vf)
    r0, v0 = bc[0], bc[1]
    gusts = (env.gusts.t, env.gusts.w)
    if warm_start is not None and warm_start.success:
        result = _plan.plan_warm(bc, float(t0), kernel_options(options), gusts, env.params, _cheb.tables(),
                                 warm_start.forcing.arrays, float(warm_start.t0), float(warm_start.T))
    else:
        result = _plan.plan_cold(bc, float(t0), kernel_options(options), gusts, env.params, _cheb.tables())
    return _plan_of(result, r0, v0, t0, start)


def _boundary_conditions(r0, v0, rf, vf) -> np.ndarray:
    """The rows ``r0, v0, rf, vf`` as one new (4, 3) float array (each given as 3 numbers)."""
    try:
        bc = np.array((r0, v0, rf, vf), dtype=float)  # one call: the common case
    except ValueError:  # ragged: a vector given as (1, 3) or (3, 1)
        bc = None
    if bc is None or bc.shape != (4, 3):
        bc = np.array([np.asarray(x, dtype=float).reshape(3) for x in (r0, v0, rf, vf)])
    return bc


@functools.cache
def kernel_options(options: PlanOptions) -> _k.IterateOptions:
    """The kernels' form of ``options``."""
    return _k.IterateOptions(max(options.N, 1), options.M, options.tol or 0.0,
                             _k.METHOD_CODES[options.integration], options.switch_nodes)


def status_and_message(code: int, T: float) -> tuple[int, str]:
    """``Plan.status`` and message of a kernel status ``code`` whose last time was ``T``."""
    status, message = _KERNEL_STATUS[code]
    if code == _k.K_NO_ROOT:
        message = f"no optimal time near T = {T:.6g} s"
    return status, message


def _plan_of(result, r0, v0, t0: float, start: float) -> Plan:
    """The :class:`Plan` of a kernel's ``(status, T, a, history, forcing)``."""
    code, T, a, history, arrays = result
    a0, a1 = a[0], a[1]
    T_hist, change_hist = history[0], history[1]
    iterations = history.shape[1]
    status, message = status_and_message(code, T)
    if status == STATUS_FAILED:  # the last iterate is no plan: report none
        return _failed(message, r0, v0, t0, start, iterations=int(iterations), T_history=T_hist)
    t, f, F, Phi, m, method_code = arrays
    method = _METHOD_NAMES[method_code]
    return Plan(
        T=float(T), a0=a0, a1=a1, iterations=int(iterations),
        T_history=T_hist, change_history=change_hist,
        cost=float(_k.cost(T, a0, a1)), compute_s=time.perf_counter() - start,
        status=status, message=message, forcing=Forcing(t, f, F, Phi, m, method),
        r0=r0, v0=v0, t0=t0,
    )


def warm_up() -> None:
    """Load (or compile, the first time) the kernels, so the first real plan is fast.

    Processes with a deadline (the guidance node) call this before they start.
    """
    from mavguide.model.gusts import GustProfile

    env = Environment(gusts=GustProfile(np.array([1.0]), np.array([[0.0, 0.0], [1.0, 1.0]])))
    plan = plan_landing([10.0, 10.0, 1000.0], [0.0, 0.0, -50.0], np.zeros(3), np.array([0.0, 0.0, -0.1]),
                        env, PlanOptions(N=3, M=20))
    plan_landing(plan.r0, plan.v0, np.zeros(3), np.array([0.0, 0.0, -0.1]), env, PlanOptions(N=3, M=20),
                 t0=0.5, warm_start=plan)


def spectral_forcing(t, f) -> Forcing:
    """The spectral :class:`Forcing` of samples ``f`` on Chebyshev-Lobatto pieces ``t``.

    Each run of strictly increasing nodes is one piece (doubled nodes separate
    them) whose nodes are the Chebyshev-Lobatto points of its degree (at most
    ``_chebyshev.MAX_NODES``, else ValueError); ``F`` and
    ``Phi`` are the exact integrals of each piece's interpolant, ``m`` its coefficients.
    """
    t = np.ascontiguousarray(t, dtype=float)
    f = np.ascontiguousarray(f, dtype=float)
    check_samples(t, f)
    check_spectral_nodes(t)
    seg_start, seg_n = _pieces.runs(t)
    F, Phi, coef, _, _ = _pieces.spectral_integrate(t, f, seg_start, seg_n, _cheb.tables())
    return Forcing(t, f, F, Phi, coef, "spectral")


def _failed(message: str, r0, v0, t0: float, start: float, iterations: int = 0,
            T_history=()) -> Plan:
    """A failed plan: NaN time and coefficients, the message, what was tried."""
    nan3 = np.full(3, np.nan)
    return Plan(
        T=float("nan"), a0=nan3, a1=nan3.copy(), iterations=iterations,
        T_history=np.asarray(T_history), change_history=np.empty(0), cost=float("nan"),
        compute_s=time.perf_counter() - start, status=STATUS_FAILED, message=message,
        forcing=Forcing.constant(np.zeros(3)), r0=r0, v0=v0, t0=t0,
    )
