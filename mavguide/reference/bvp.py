"""Reference solver: the full nonlinear free-final-time TPBVP by collocation.

This is our counterpart of the paper's MATLAB ``bvp4c`` baseline, built on
``scipy.integrate.solve_bvp`` (the same collocation family). With the control
``a_c = -lambda_v`` the necessary conditions are, in scaled time ``tau = t / T``,

    r'   = T v
    v'   = T (f(t, r, v) - lambda_v)
    l_r' = -T (df/dr)^T lambda_v
    l_v' = -T (l_r + (df/dv)^T lambda_v)

with ``r(0) = r0``, ``v(0) = v0``, ``r(1) = r_f``, ``v(1) = v_f`` and, for the
unknown parameter ``T``, the free-final-time condition ``H(1) = 0`` where
``H = -|l_v|^2 / 2 + l_r . v + l_v . f`` (the costate of time vanishes at the
free final time). The Jacobians of ``f`` are analytic
(:func:`mavguide.model.physics.perturbation_jacobians`). The initial guess is the
paper's: the analytic solution of the constant-``f`` problem (Eq. 8).

Collocation can converge to a spurious branch (``T < 0``) or not at all; both
are reported in the result's ``status`` and ``message``. When the tolerance
cannot be met within ``max_nodes`` (gust jumps make the collocation residual
large at the switches), the last iterate is kept with status 1, as MATLAB's
bvp4c returns its last mesh with a warning; the caller decides whether to use it.
A spurious or non-finite iterate is never returned as a solution.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import simpson, solve_bvp

from mavguide.guidance.planning.linear import Forcing, autonomous_time, coefficients, linear_trajectory
from mavguide.model.physics import Environment
from mavguide.reference.split import INITIAL_NODES, piece_cost, piece_costate, solve_split, warm_plan

STATUS_OK = 0
STATUS_NOT_CONVERGED = 1  # tolerance not met within max_nodes: last iterate kept (bvp4c's warning)
STATUS_SPURIOUS = 2  # converged to a non-physical branch (T <= 0 or non-finite)
STATUS_BAD_GUESS = 3  # no initial guess (the autonomous problem has no optimal time)
#: Solves of :func:`solve_reference_split` at most: the switches are re-chosen after each.
SPLIT_ATTEMPTS = 3


@dataclass
class ReferenceSolution:
    """Result of :func:`solve_reference`.

    Attributes
    ----------
    status : int
        0 success, 1 solve_bvp did not converge, 2 spurious branch, 3 no guess.
    message : str
    T : float
        Final time (s); NaN on failure.
    cost : float
        ``1/2 int |lambda_v|^2 dt``; NaN on failure.
    nodes : int
        Mesh nodes of the final collocation mesh.
    compute_s : float
        Wall time of the solve.
    sol : callable or None
        ``sol(tau) -> (12, n)`` cubic interpolant of ``(r, v, l_r, l_v)``.
    """

    status: int
    message: str
    T: float
    cost: float
    nodes: int
    compute_s: float
    sol: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)
    t0: float = 0.0
    # plan time t (n,) -> lambda_v (n, 3); from sol when None
    lam_v: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)

    @property
    def success(self) -> bool:
        return self.status == STATUS_OK

    @property
    def usable(self) -> bool:
        """A finite positive-T iterate exists (converged, or tolerance not met)."""
        return self.sol is not None or self.lam_v is not None

    def control(self, t) -> np.ndarray:
        """``a_c(t) = -lambda_v(t)`` at plan time ``t`` (scalar -> (3,), array -> (n, 3))."""
        t = np.asarray(t, dtype=float)
        times = np.atleast_1d(t)
        if self.lam_v is not None:
            lam_v = self.lam_v(times)
        else:
            assert self.sol is not None, "the reference solve has no usable solution"
            lam_v = self.sol(times / self.T)[9:12].T
        return -lam_v[0] if t.ndim == 0 else -lam_v


def solve_reference(r0, v0, rf, vf, env: Environment, t0: float = 0.0, tol: float = 1e-3,
                    initial_nodes: int = 100, max_nodes: int = 1000,
                    T_guess: float | None = None) -> ReferenceSolution:
    """Solve the nonlinear landing TPBVP with ``solve_bvp``.

    Parameters
    ----------
    r0, v0, rf, vf : array_like, shape (3,)
    env : Environment
    t0 : float
        Scenario time of the initial state.
    tol : float
        ``solve_bvp`` tolerance (1e-3, like bvp4c's default ``RelTol``).
    initial_nodes : int
        Nodes of the initial mesh (uniform in ``tau``).
    max_nodes : int
        Mesh size limit (scipy's default; bvp4c's default for 12 equations is 833).
    T_guess : float, optional
        Replace the guess's final time (the trajectory guess stays the paper's);
        for studies of the solver's branches.

    Returns
    -------
    ReferenceSolution
    """
    start = time.perf_counter()
    r0, v0, rf, vf = (np.asarray(x, dtype=float).reshape(3) for x in (r0, v0, rf, vf))
    try:
        tau, y_guess, T_paper = _initial_guess(r0, v0, rf, vf, env, t0, initial_nodes)
    except ValueError as exc:
        return ReferenceSolution(STATUS_BAD_GUESS, str(exc), np.nan, np.nan, 0,
                                 time.perf_counter() - start)

    def rhs(x, y, p):
        return _rhs(x, y, p[0], env, t0)

    def bc(ya, yb, p):
        return _boundary_residuals(ya, yb, p[0], r0, v0, rf, vf, env, t0)

    with np.errstate(all="ignore"):
        sol = solve_bvp(rhs, bc, tau, y_guess, p=[T_paper if T_guess is None else T_guess], tol=tol,
                        max_nodes=max_nodes)
    elapsed = time.perf_counter() - start
    T = float(sol.p[0])
    nodes = int(sol.x.size)
    if not (np.isfinite(T) and T > 0.0 and np.all(np.isfinite(sol.y))):
        return ReferenceSolution(STATUS_SPURIOUS, f"spurious branch: T = {T:.6g} s ({sol.message})",
                                 np.nan, np.nan, nodes, elapsed)
    if sol.status == 2:  # singular collocation Jacobian: the iterate means nothing
        return ReferenceSolution(STATUS_NOT_CONVERGED, f"solve_bvp: {sol.message}", np.nan,
                                 np.nan, nodes, elapsed)
    if not sol.success:
        return ReferenceSolution(STATUS_NOT_CONVERGED, f"tolerance not met: {sol.message}", T,
                                 _cost(sol, T), nodes, elapsed, sol.sol, t0)
    return ReferenceSolution(STATUS_OK, "converged", T, _cost(sol, T), nodes, elapsed, sol.sol, t0)


def _initial_guess(r0, v0, rf, vf, env, t0, n):
    """The paper's guess on a uniform mesh of ``n`` nodes: ``(tau, y, T)``."""
    guess, T = _initial_guess_function(r0, v0, rf, vf, env, t0)
    tau = np.linspace(0.0, 1.0, n)
    return tau, guess(tau * T), T


def _rhs(tau, y, T, env: Environment, t0: float):
    r, v, lam_r, lam_v = y[0:3].T, y[3:6].T, y[6:9].T, y[9:12].T
    t = t0 + tau * T
    f = env.accel(t, r, v)
    dfdr, dfdv = env.jacobians(t, r, v)
    dlam_r = -np.einsum("kij,ki->kj", dfdr, lam_v)
    dlam_v = -(lam_r + np.einsum("kij,ki->kj", dfdv, lam_v))
    return T * np.vstack([v.T, (f - lam_v).T, dlam_r.T, dlam_v.T])


def _boundary_residuals(ya, yb, T, r0, v0, rf, vf, env: Environment, t0: float):
    rb, vb, lam_rb, lam_vb = yb[0:3], yb[3:6], yb[6:9], yb[9:12]
    # f just before the final time: the gust in force at the end of the flight.
    f_end = env.accel(np.array([t0 + T]), rb[None, :], vb[None, :], left=np.array([True]))[0]
    hamiltonian = -0.5 * lam_vb @ lam_vb + lam_rb @ vb + lam_vb @ f_end
    return np.concatenate([ya[0:3] - r0, ya[3:6] - v0, rb - rf, vb - vf, [hamiltonian]])


def _cost(sol, T: float, samples: int = 2001) -> float:
    """``1/2 int_0^T |lambda_v|^2 dt`` by Simpson's rule on the dense solution."""
    tau = np.linspace(0.0, 1.0, samples)
    lam_v = sol.sol(tau)[9:12]
    return float(0.5 * T * simpson(np.sum(lam_v * lam_v, axis=0), x=tau))


def solve_reference_split(r0, v0, rf, vf, env: Environment, t0: float = 0.0, tol: float = 1e-5,
                          initial_nodes: int = INITIAL_NODES, max_nodes: int = 20000,
                          T_expected: float | None = None, warm_start: bool = True) -> ReferenceSolution:
    """The same TPBVP by collocation with a mesh node on each side of every gust switch.

    Collocation cannot meet its tolerance across a jump of ``f`` (the gusts):
    here each piece between two switches has its own time scale and its gust
    constant (see :mod:`mavguide.reference.split`); the last piece ends at the
    unknown ``T``. This is the accurate reference for gusty cases;
    :func:`solve_reference` stays the counterpart of bvp4c.

    Parameters
    ----------
    r0, v0, rf, vf, env, t0, max_nodes
        As :func:`solve_reference`.
    initial_nodes : int
        Nodes of the initial mesh of every piece.
    tol : float
        ``solve_bvp`` tolerance, tighter than the one-piece solve's (1e-5:
        landing errors of ~1e-8 m), since here it can be met.
    T_expected : float, optional
        Final time that decides which switches fall inside the flight (default:
        that of the guess). When the solve ends before the last switch assumed,
        or passes one it did not assume, it is solved again with the switches
        before the ``T`` it found (up to :data:`SPLIT_ATTEMPTS` solves, the
        compute time of all of them counted); a solution still ending on the
        wrong side of a switch is reported as spurious, not returned.
    warm_start : bool
        Start from Algorithm 1's plan (our default variant; its compute time is
        counted), else from the paper's guess. Without a plan the paper's guess is used.

    Returns
    -------
    ReferenceSolution
    """
    start = time.perf_counter()
    r0, v0, rf, vf = (np.asarray(x, dtype=float).reshape(3) for x in (r0, v0, rf, vf))
    try:
        paper_guess, T_paper = _initial_guess_function(r0, v0, rf, vf, env, t0)
    except ValueError as exc:
        return ReferenceSolution(STATUS_BAD_GUESS, str(exc), np.nan, np.nan, 0, time.perf_counter() - start)
    plan = warm_plan(r0, v0, rf, vf, env, t0) if warm_start else None
    T_guess = plan.T if plan is not None else T_paper
    T_exp = T_guess if T_expected is None else float(T_expected)
    for _ in range(SPLIT_ATTEMPTS):
        switches = env.gusts.switches_between(t0, t0 + T_exp) - t0
        sol, T_found = _split_once(r0, v0, rf, vf, env, t0, switches, plan, paper_guess, T_exp, tol,
                                   initial_nodes, max_nodes)
        if not (np.isfinite(T_found) and T_found > 0.0):
            break
        if env.gusts.switches_between(t0, t0 + T_found).size == switches.size:
            break
        T_exp = T_found
        if sol.status in (STATUS_OK, STATUS_NOT_CONVERGED):
            sol = ReferenceSolution(STATUS_SPURIOUS, f"spurious: T = {T_found:.6g} s passes a gust switch "
                                    "the pieces did not assume", np.nan, np.nan, sol.nodes, sol.compute_s)
    return dataclasses.replace(sol, compute_s=time.perf_counter() - start)


def _split_once(r0, v0, rf, vf, env: Environment, t0: float, switches: np.ndarray, plan, paper_guess,
                T_guess: float, tol: float, initial_nodes: int, max_nodes: int) -> tuple[ReferenceSolution, float]:
    """One solve of :func:`solve_reference_split`: the solution and the final time it ended at (NaN if none)."""
    sol, starts, durations = solve_split(r0, v0, rf, vf, env, t0, switches, plan, paper_guess, T_guess, tol,
                                         max_nodes, initial_nodes)
    T, nodes = float(sol.p[0]), int(sol.x.size)
    if not (np.isfinite(T) and T > starts[-1] and np.all(np.isfinite(sol.y))):
        return ReferenceSolution(STATUS_SPURIOUS, f"spurious: T = {T:.6g} s, before the last gust switch "
                                 f"assumed ({starts[-1]:.6g} s) or non-finite ({sol.message})",
                                 np.nan, np.nan, nodes, 0.0), T
    if sol.status == 2:
        return ReferenceSolution(STATUS_NOT_CONVERGED, f"solve_bvp: {sol.message}", np.nan, np.nan, nodes,
                                 0.0), np.nan
    lam_v = piece_costate(sol.sol, starts, durations(T))
    cost = piece_cost(sol.sol, durations(T))
    status, message = (STATUS_OK, f"converged ({starts.size} pieces)") if sol.success else \
        (STATUS_NOT_CONVERGED, f"tolerance not met: {sol.message}")
    return ReferenceSolution(status, message, T, cost, nodes, 0.0, None, t0, lam_v), T


def _initial_guess_function(r0, v0, rf, vf, env, t0):
    """The paper's guess as a function of plan time: ``guess(t) -> (12, n)``, and its T."""
    f0 = env.accel(np.array([t0]), r0[None, :], v0[None, :])[0]
    T = autonomous_time(r0, v0, rf, vf, f0)
    forcing = Forcing.constant(f0)
    a0, a1 = coefficients(T, r0, v0, rf, vf, f0 * T, 0.5 * f0 * T * T)

    def guess(t):
        r, v = linear_trajectory(t, r0, v0, a0, a1, forcing)
        return np.hstack([r, v, np.tile(-a1, (t.size, 1)), a0 + a1 * t[:, None]]).T

    return guess, T
