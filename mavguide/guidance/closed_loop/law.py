"""Closed-loop guidance law around Algorithm 1, pure numerics (no I/O).

:class:`ClosedLoopGuidance` turns measured states into acceleration commands:

- it replans from the measured state at ``replan_rate`` (sim time) over the
  remaining time to go, warm-started from the previous plan;
- once the time to go drops below ``freeze_tgo`` it stops replanning and flies
  the last plan, so the gains (``a0 ~ 6 dr / T^2``) never blow up;
- the command for a step ``[t, t + dt]`` is the plan's control averaged over the
  step, so a zero-order-hold vehicle gets exactly the planned velocity change;
- a disturbance observer (on by default) estimates the acceleration the model
  does not know (the gusts, unknown to the guidance) from the measured velocity
  change over the last step, and the command cancels it: between gust switches
  the vehicle then flies the plan (exactly, in lockstep, once the estimate has
  settled), including while the plan is frozen;
- for a vehicle with noisy, late sensors an extended Kalman filter
  (:mod:`~mavguide.guidance.closed_loop.estimator`, ``GuidanceSettings.estimator``) replaces the
  observer: it estimates ``(r, v, d)`` on the measurements' delayed time base and
  predicts the state to the time the next command reaches the engine, and the plan
  is made and flown from there;
- a known engine (:mod:`~mavguide.guidance.closed_loop.engine`: bounds, delay, lag) is modelled,
  so the estimator's input is the thrust delivered, and the command leads the lag.

The guidance node (MAVLink I/O) and :func:`fly` (a reference closed-loop
simulation of the true dynamics with the same zero-order hold, through the one
true-dynamics integrator of :mod:`mavguide.truth`) both use it.
"""
from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field, replace

import numpy as np

from mavguide.defaults import FREEZE_TGO, OBSERVER_GAIN, REPLAN_RATE, TARGET_POSITION, TARGET_VELOCITY
from mavguide.guidance.closed_loop.background import BoundsSearch, SearchJob
from mavguide.guidance.closed_loop.bounded import BoundedPlan, bounded_plan
from mavguide.guidance.closed_loop.braking import brake_command
from mavguide.guidance.closed_loop.engine import EngineModel, EngineSettings, lead_command
from mavguide.guidance.closed_loop.estimator import EstimatorSettings, StateEstimator
from mavguide.guidance.closed_loop.terminal import TerminalDescent
from mavguide.guidance.planning.algorithm1 import Plan, PlanOptions, plan_landing
from mavguide.model.physics import Environment
from mavguide.truth.errors import errors_at_end
from mavguide.truth.integrate import integrate
from mavguide.truth.laws import VECTOR, ThrustLaw

#: Scenario seconds between two searches over final times when the plans stay outside the
#: bounds (between them a replan tries only the final time it flies).
BOUNDS_SEARCH_PERIOD = 1.0

DEFAULT_RF = TARGET_POSITION
DEFAULT_VF = TARGET_VELOCITY


@dataclass(frozen=True)
class GuidanceSettings:
    """Settings of the closed loop.

    Parameters
    ----------
    rf, vf : tuple of float
        Target position and velocity (ENU).
    replan_rate : float
        Replans per second of sim time.
    freeze_tgo : float
        Below this time to go (s) the last plan is flown without replanning.
    options : PlanOptions
        Algorithm 1 settings for every plan.
    observer_gain : float
        Weight of each new disturbance measurement in the estimate (1: the
        last step's estimate alone, 0: observer off). Below 1 the estimate
        stays stable when the vehicle applies commands a step late (real-time
        vehicles): with a one-step delay the error obeys e' = e - g e'', whose
        roots have modulus sqrt(g).
    max_disturbance : float
        Bound on the estimate's size (m/s^2): gusts push ~0.05 m/s^2, so a
        larger estimate means the model is wrong, not the wind.
    terminal : TerminalDescent
        What is flown once the plan has run out before touchdown.
    estimator : EstimatorSettings or None
        The Kalman filter's noise figures; None: the measured state is exact and
        the observer estimates the disturbance.
    engine : EngineSettings
        The engine's nominal bounds, delay and lag (default: ideal).
    aim_sigmas : float
        With an estimator, the plans end this many standard deviations of the
        altitude estimate above the target (:meth:`ClosedLoopGuidance.aim_point`).
    """

    rf: tuple = DEFAULT_RF
    vf: tuple = DEFAULT_VF
    replan_rate: float = REPLAN_RATE
    freeze_tgo: float = FREEZE_TGO
    options: PlanOptions = PlanOptions()
    observer_gain: float = OBSERVER_GAIN
    max_disturbance: float = 2.0
    terminal: TerminalDescent = TerminalDescent()
    estimator: EstimatorSettings | None = None
    engine: EngineSettings = EngineSettings()
    aim_sigmas: float = 3.0

    def __post_init__(self):
        if not 0.0 <= self.observer_gain <= 1.0:
            raise ValueError(f"observer gain must be in [0, 1] (got {self.observer_gain})")
        if not self.max_disturbance >= 0.0:
            raise ValueError(f"max disturbance must be >= 0 (got {self.max_disturbance})")
        if not self.replan_rate > 0.0:
            raise ValueError(f"replan rate must be positive (got {self.replan_rate})")
        if not self.aim_sigmas >= 0.0:
            raise ValueError(f"aim sigmas must be >= 0 (got {self.aim_sigmas})")
        if not self.freeze_tgo >= 0.0:
            raise ValueError(f"freeze time to go must be >= 0 (got {self.freeze_tgo})")


@dataclass
class GuidanceStats:
    """What the loop did: plans made and failed, their compute times, energy flown."""

    plans: int = 0
    plan_failures: int = 0
    compute_s: list = field(default_factory=list)
    energy: float = 0.0  # 1/2 sum |a_c|^2 dt of the commands issued
    last_failure: str = ""
    bounded_plans: int = 0  # plans flown in another final time than the optimal, to stay in the bounds
    infeasible_plans: int = 0  # plans that could not be made to stay in the bounds

    def summary(self) -> dict:
        times = self.compute_s
        return {
            "plans": self.plans, "plan_failures": self.plan_failures,
            "plan_compute_median_s": statistics.median(times) if times else None,
            "plan_compute_max_s": max(times) if times else None,
            "energy": self.energy, "bounded_plans": self.bounded_plans,
            "infeasible_plans": self.infeasible_plans, "infeasible": self.infeasible_plans > 0,
        }


class ClosedLoopGuidance:
    """Replanning guidance law: measured state in, acceleration command out.

    Parameters
    ----------
    settings : GuidanceSettings
    env : Environment
        What the guidance believes: by default drag and gravity, no gusts.
    background : bool
        Search the bounded plans in a worker thread (:mod:`~mavguide.guidance.closed_loop.background`)
        and fly the last plan found meanwhile: for a real-time vehicle, whose setpoints must not wait
        for a search. Off (the default), the search is part of the replan, as a lockstep flight needs.
    """

    def __init__(self, settings: GuidanceSettings, env: Environment, background: bool = False):
        self.settings = settings
        self.env = env
        self.rf = np.asarray(settings.rf, dtype=float)
        self.vf = np.asarray(settings.vf, dtype=float)
        self.plan: Plan | None = None
        self.stats = GuidanceStats()
        self.disturbance = np.zeros(3)  # estimated unmodelled acceleration (ENU)
        self._last_replan_t = -np.inf
        self._previous: tuple | None = None  # (t, r, v, a_c issued) of the last observed step
        self.terminal_steps = 0  # commands of the terminal descent law
        self.engine = EngineModel(settings.engine)
        self._optimal: Plan | None = None  # the last free-time optimal plan
        self._bounded_end: float | None = None  # final time (scenario) of the bounded plan flown
        self._last_search_t = -np.inf  # scenario time of the last search over final times
        self.infeasible: float | None = None  # by how much the last plan exceeds the bounds (None: inside)
        self.estimator = None if settings.estimator is None else StateEstimator(settings.estimator, env)
        self._modelled = settings.estimator is not None or settings.engine != EngineSettings()
        self.braking = False  # aborted: the whole thrust against the velocity, no more plans (:meth:`brake`)
        self._search = BoundsSearch() if background and settings.engine.bounded else None

    def time_to_go(self, t: float) -> float:
        """Remaining time of the current plan at scenario time ``t`` (inf before any plan)."""
        return np.inf if self.plan is None else self.plan.t0 + self.plan.T - t

    def update(self, t: float, r, v) -> Plan | None:
        """Replan from the state ``(r, v)`` at scenario time ``t`` if it is due.

        Returns the new plan when one was made (successful or not), else None.
        A failed plan is counted and the previous one kept. In the background mode a
        bounded plan is returned when its search has finished (:meth:`collect`), and a
        replan due while a search runs waits for it.
        """
        collected = self.collect()
        # Slack for clocks that arrive rounded (float32 scenario time over MAVLink).
        period = 1.0 / self.settings.replan_rate
        due = self.plan is None or t - self._last_replan_t >= period - min(1e-3, 0.01 * period)
        if not due or self.time_to_go(t) < self.settings.freeze_tgo or self.searching:
            return collected
        aim = self.aim_point()
        new = plan_landing(r, v, aim, self.vf, self.env, self.settings.options, t0=t,
                           warm_start=self._optimal or self.plan)
        self._last_replan_t = t
        if new.success:
            self._optimal = new  # warm starts come from the free-time optimum, not a bounded plan
            if self.settings.engine.bounded:
                job = self._job(new, aim)
                if self._search is not None:
                    self._search.start(job)
                    return collected
                new = self._bounded(job, bounded_plan(new, job.rf, job.vf, job.env, job.engine, keep_T=job.keep_T,
                                                      search=job.search))
        self._take(new)
        return new

    @property
    def searching(self) -> bool:
        """A bounded-plan search runs in the background."""
        return self._search is not None and self._search.busy

    def collect(self, timeout: float = 0.0) -> Plan | None:
        """The plan of a finished background search (waiting up to ``timeout`` s), now the plan flown;
        None when no search has finished."""
        done = None if self._search is None else self._search.collect(timeout)
        if done is None:
            return None
        plan = self._bounded(*done)
        self._take(plan)
        return plan

    def _take(self, new: Plan) -> None:
        """Count a plan made and fly it (a failed one: keep the previous)."""
        self.stats.plans += 1
        self.stats.compute_s.append(new.compute_s)
        if new.success:
            self.plan = new
        else:
            self.stats.plan_failures += 1
            self.stats.last_failure = new.message

    def command(self, t: float, dt: float, r=None, v=None, lead: float = 0.0) -> np.ndarray:
        """Control ``a_c`` (ENU) to hold over ``[t + lead, t + lead + dt]``.

        ``t`` is the time of the state the command answers, ``lead`` how much later
        the vehicle will start applying it (the link's delay, in vehicle time). The
        command is the plan's mean over the step it will be applied on, minus the
        estimated disturbance. Once the plan has run out (``t + lead`` past its end)
        and the state ``(r, v)`` is given, the terminal descent law is flown instead;
        without a state the final control is held (the reference simulation, which
        lands at the plan's end).
        """
        if self.braking and v is not None:
            return brake_command(v, self.settings.engine.thrust_max)
        if self.plan is None:
            raise RuntimeError("no plan yet: call update() with a state first")
        start = t - self.plan.t0 + lead
        lag = self.settings.engine.lag
        horizon = max(dt, lag)  # with a lag, the command sets the mean thrust over the lag's time
        if start > self.plan.T and r is not None and v is not None:
            self.terminal_steps += 1
            r, v = np.asarray(r, dtype=float), np.asarray(v, dtype=float)
            f = self.env.accel(np.array([t]), r[None, :], v[None, :])[0]
            u = self.settings.terminal.command(r, v, self.rf, self.vf, f, self.disturbance)
        else:
            u = self.plan.control(min(max(start + 0.5 * horizon, 0.0), self.plan.T)) - self.disturbance
        if self.estimator is not None:
            u = u / self.estimator.thrust_gain  # the engine delivers (1 + s) times what it is told
        if not lag:
            return u
        return lead_command(u, self.engine.output(t + lead), lag, dt)

    def observe(self, t: float, r, v, applied=None) -> None:
        """Take the state measured at scenario time ``t``.

        Accounts the energy of the command held since the previous state, and
        updates the disturbance estimate: over the last step the velocity changed
        by ``int (f + a_c + d)``; with the model's ``f`` averaged over the step's
        ends (trapezoid) the rest is ``d``. ``applied`` is the command the vehicle
        says it held over that step (through a delaying link it is not the one
        issued at the previous state); by default the one issued then.
        """
        r, v = np.asarray(r, dtype=float), np.asarray(v, dtype=float)
        if self._previous is not None and self._previous[3] is not None:
            t_prev, r_prev, v_prev, a_prev = self._previous
            if applied is not None:
                a_prev = np.asarray(applied, dtype=float)
            dt = t - t_prev
            if dt > 0.0:
                self.stats.energy += 0.5 * float(a_prev @ a_prev) * dt
                if self._modelled:
                    a_prev = self.engine.mean(t_prev, t)  # what the engine delivered, as far as is known
                gain = 0.0 if self.estimator is not None else self.settings.observer_gain
                if gain > 0.0:
                    f = self.env.step_accel(t_prev, r_prev, v_prev, t, r, v)
                    measured = (v - v_prev) / dt - a_prev - 0.5 * (f[0] + f[1])
                    estimate = self.disturbance + gain * (measured - self.disturbance)
                    if not all(map(math.isfinite, estimate.tolist())):
                        estimate = self.disturbance  # a corrupt measurement must not poison the estimate
                    size = np.linalg.norm(estimate)
                    limit = self.settings.max_disturbance
                    self.disturbance = estimate if size <= limit else estimate * (limit / size)
        self._previous = (t, r, v, None)

    def answer(self, t: float, dt: float, r, v, lead: float = 0.0, applied=None) -> tuple[np.ndarray, Plan | None]:
        """The whole control step for a measured state at scenario time ``t``: observe,
        estimate, replan when due, command and issue. Returns the command and the new plan
        (None when no plan was made).

        Without an estimator the state is taken as exact (:meth:`observe`, :meth:`update`,
        :meth:`command` with ``lead``). With one, the filter takes the measurement and
        predicts the state to ``t + lead + engine delay``, when the command will reach the
        engine; the plan is made and flown from there.
        """
        self.observe(t, r, v, applied=applied)
        start = t + lead + self.settings.engine.delay
        if self.estimator is None:  # the state at t, the command applied from start
            t_plan, r_plan, v_plan = t, np.asarray(r, dtype=float), np.asarray(v, dtype=float)
        else:  # the state predicted to start
            t_plan, (r_plan, v_plan) = start, self.estimate(t, r, v, start)
        new = None if self.braking else self.update(t_plan, r_plan, v_plan)
        a_c = self.command(t_plan, dt, r_plan, v_plan, lead=start - t_plan)
        self.issue(a_c, start=start)
        return a_c, new

    def estimate(self, t: float, r, v, until: float) -> tuple[np.ndarray, np.ndarray]:
        """Filter the measurement stamped ``t`` (of the state ``delay`` earlier) and predict
        the state at ``until``."""
        assert self.estimator is not None
        measured_at = t - self.estimator.settings.delay
        if not self.estimator.ready:
            self.estimator.start(measured_at, r, v)
        else:
            self.estimator.predict(measured_at, self.engine.mean)
            self.estimator.update(r, v)
        self.disturbance = self.estimator.disturbance
        return self.estimator.predicted(until, self.engine.mean)

    def filled(self, r, v) -> tuple[np.ndarray, np.ndarray]:
        """The measured state with the parts the estimator does not use taken from its estimate."""
        if self.estimator is None:
            return np.asarray(r, dtype=float).copy(), np.asarray(v, dtype=float).copy()
        return self.estimator.filled(r, v)

    def _job(self, optimal: Plan, aim: np.ndarray) -> SearchJob:
        """The bounded plan's search for the optimum ``optimal``: keep the final time flown if it is
        still feasible; search the final times at most every :data:`BOUNDS_SEARCH_PERIOD`."""
        keep = None if self._bounded_end is None else self._bounded_end - optimal.t0
        search = optimal.t0 - self._last_search_t >= BOUNDS_SEARCH_PERIOD
        return SearchJob(optimal, aim, self.vf, self.env, self.delivered_bounds(), keep, search)

    def _bounded(self, job: SearchJob, bounded: BoundedPlan) -> Plan:
        """The plan flown when the engine is bounded: the optimum, or the feasible final time
        nearest it, or (no feasible one) the plan that exceeds the bounds least."""
        optimal = job.optimal
        if bounded.searched > 1:
            self._last_search_t = optimal.t0
        self._bounded_end = None if bounded.plan is optimal else optimal.t0 + bounded.plan.T
        self.stats.bounded_plans += int(bounded.plan is not optimal)
        self.stats.infeasible_plans += int(not bounded.feasible)
        self.infeasible = None if bounded.feasible else bounded.excess
        return bounded.plan

    def delivered_bounds(self) -> EngineSettings:
        """The engine's bounds on the thrust it delivers: the nominal ones times the estimated
        thrust gain (:attr:`StateEstimator.thrust_gain`); the plans are made in delivered thrust."""
        engine = self.settings.engine
        gain = 1.0 if self.estimator is None else self.estimator.thrust_gain
        if gain == 1.0:
            return engine
        return replace(engine, thrust_min=engine.thrust_min * gain, thrust_max=engine.thrust_max * gain)

    def brake(self) -> None:
        """Abort the landing: from now on the command is the engine's whole thrust against the
        velocity (:func:`~mavguide.guidance.closed_loop.braking.brake_command`), and no plan is made."""
        self.braking = True

    def restart(self) -> None:
        """Forget the estimate and the engine's history (the vehicle flew on its own meanwhile):
        the next measurement starts the filter, and the next step replans from it."""
        if self.estimator is not None:
            self.estimator.forget()
        self.engine = EngineModel(self.settings.engine)
        self._previous = None
        self.force_replan()

    def aim_point(self) -> np.ndarray:
        """Where the plans end: the target, raised by ``aim_sigmas`` standard deviations of the
        estimated altitude. A vehicle lower than it believes would meet the ground before its
        plan's end, still braking (at 2-4 m/s^2 in the last second); raised, it arrives a
        little above the pad and the terminal descent sets it down at the target's speed."""
        if self.estimator is None or not self.estimator.ready:
            return self.rf
        sigma_z = float(np.sqrt(max(self.estimator.P[2, 2], 0.0)))
        return self.rf + np.array([0.0, 0.0, self.settings.aim_sigmas * sigma_z])

    def force_replan(self) -> None:
        """Make the next :meth:`update` replan whatever the replan clock says."""
        self._last_replan_t = -np.inf

    def issue(self, a_c, start: float | None = None) -> None:
        """The command sent for the state last observed (held until the next one); ``start``:
        when it reaches the engine (for the engine model)."""
        if self._previous is not None:
            self._previous = (*self._previous[:3], np.asarray(a_c, dtype=float))
        if self._modelled and start is not None:
            self.engine.enter(start, a_c)

    def finish(self, t_end: float) -> None:
        """Account the last command up to the end of the flight (touchdown)."""
        if self._previous is not None and self._previous[3] is not None:
            a_prev = self._previous[3]
            self.stats.energy += 0.5 * float(a_prev @ a_prev) * max(t_end - self._previous[0], 0.0)
            self._previous = (*self._previous[:3], None)


def fly(r0, v0, truth: Environment, guidance: ClosedLoopGuidance, rate: float = 50.0,
        max_time: float = 200.0, method: str = "rk4"):
    """Reference closed-loop simulation: true dynamics, zero-order-hold commands.

    Each step of ``1/rate`` s flies the held command through the one
    true-dynamics integrator (:func:`mavguide.truth.integrate.integrate`, cut at
    the gust switches), which stops at touchdown, located inside the step.

    Returns
    -------
    dict
        ``t``, ``r``, ``v`` at touchdown (ENU), ``eps_r``, ``eps_v`` against the
        guidance target, plus the guidance statistics; ``landed`` False if
        ``max_time`` passed first.
    """
    dt = 1.0 / rate
    r, v = np.asarray(r0, dtype=float), np.asarray(v0, dtype=float)
    t = 0.0
    while t < max_time:
        guidance.observe(t, r, v)
        guidance.update(t, r, v)
        a_c = guidance.command(t, dt)
        res = integrate(truth, ThrustLaw(VECTOR, a_c), (t, t + dt), r, v, method=method)
        if not res.success:
            raise FloatingPointError(f"true-dynamics integration failed at t = {t:.3f} s: {res.message}")
        guidance.issue(a_c)
        if res.touchdown:
            guidance.finish(res.t)
            return _touchdown(res.t, res.r, res.v, guidance, landed=True)
        r, v, t = res.r, res.v, t + dt
    return _touchdown(t, r, v, guidance, landed=False)


def _touchdown(t, r, v, guidance: ClosedLoopGuidance, landed: bool) -> dict:
    ev = errors_at_end(np.concatenate([r, v]), guidance.rf, guidance.vf)
    return {
        "landed": landed, "t": float(t), "r_enu": r.tolist(), "v_enu": v.tolist(),
        "eps_r": ev.eps_r, "eps_v": ev.eps_v,
        **guidance.stats.summary(),
    }
