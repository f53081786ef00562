"""Closed-loop guidance law around Algorithm 1, pure numerics (no I/O).

:class:`ClosedLoopGuidance` turns measured states into acceleration commands:

- it replans from the measured state at ``replan_rate`` (sim time) over the
  remaining time to go, warm-started from the previous plan;
- once the time to go drops below ``freeze_tgo`` it stops replanning and flies
  the last plan, so the gains (``a0 ~ 6 dr / T^2``) never blow up;
- the command for a step ``[t, t + dt]`` is the plan's control averaged over the
  step, so a zero-order-hold vehicle gets exactly the planned velocity change.

The guidance node (MAVLink I/O) and :func:`fly` (a reference closed-loop
simulation of the true dynamics with the same zero-order hold) both use it.
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass, field

import numpy as np

from mavguide.algorithm1 import Plan, PlanOptions, plan_landing
from mavguide.evaluate import simulate
from mavguide.physics import Environment

DEFAULT_RF = (0.0, 0.0, 0.0)
DEFAULT_VF = (0.0, 0.0, -0.1)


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
    """

    rf: tuple = DEFAULT_RF
    vf: tuple = DEFAULT_VF
    replan_rate: float = 10.0
    freeze_tgo: float = 0.2
    options: PlanOptions = PlanOptions()

    def __post_init__(self):
        if not self.replan_rate > 0.0:
            raise ValueError(f"replan rate must be positive (got {self.replan_rate})")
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

    def summary(self) -> dict:
        times = self.compute_s or [float("nan")]
        return {
            "plans": self.plans, "plan_failures": self.plan_failures,
            "plan_compute_median_s": statistics.median(times), "plan_compute_max_s": max(times),
            "energy": self.energy,
        }


class ClosedLoopGuidance:
    """Replanning guidance law: measured state in, acceleration command out.

    Parameters
    ----------
    settings : GuidanceSettings
    env : Environment
        What the guidance believes: by default drag and gravity, no gusts.
    """

    def __init__(self, settings: GuidanceSettings, env: Environment):
        self.settings = settings
        self.env = env
        self.rf = np.asarray(settings.rf, dtype=float)
        self.vf = np.asarray(settings.vf, dtype=float)
        self.plan: Plan | None = None
        self.stats = GuidanceStats()
        self._last_replan_t = -np.inf

    def time_to_go(self, t: float) -> float:
        """Remaining time of the current plan at scenario time ``t`` (inf before any plan)."""
        return np.inf if self.plan is None else self.plan.t0 + self.plan.T - t

    def update(self, t: float, r, v) -> Plan | None:
        """Replan from the state ``(r, v)`` at scenario time ``t`` if it is due.

        Returns the new plan when one was made (successful or not), else None.
        A failed plan is counted and the previous one kept.
        """
        due = self.plan is None or t - self._last_replan_t >= 1.0 / self.settings.replan_rate - 1e-9
        if not due or self.time_to_go(t) < self.settings.freeze_tgo:
            return None
        new = plan_landing(r, v, self.rf, self.vf, self.env, self.settings.options, t0=t, warm_start=self.plan)
        self._last_replan_t = t
        self.stats.plans += 1
        self.stats.compute_s.append(new.compute_s)
        if new.success:
            self.plan = new
        else:
            self.stats.plan_failures += 1
            self.stats.last_failure = new.message
        return new

    def command(self, t: float, dt: float) -> np.ndarray:
        """Control ``a_c`` (ENU) to hold over ``[t, t + dt]``: the plan's mean over the step.

        Past the plan's end the final control is held (the vehicle is within
        centimetres of the pad, sinking at ``v_f``).
        """
        if self.plan is None:
            raise RuntimeError("no plan yet: call update() with a state first")
        tau = min(max(t - self.plan.t0 + 0.5 * dt, 0.0), self.plan.T)
        return self.plan.control(tau)

    def record(self, a_c, dt: float) -> None:
        """Account the energy of a command that was actually issued for ``dt``."""
        a_c = np.asarray(a_c, dtype=float)
        self.stats.energy += 0.5 * float(a_c @ a_c) * dt


def fly(r0, v0, truth: Environment, guidance: ClosedLoopGuidance, rate: float = 50.0,
        max_time: float = 200.0):
    """Reference closed-loop simulation: true dynamics, zero-order-hold commands.

    Each step of ``1/rate`` s integrates the true dynamics with a tight DOP853
    (restarted at gust switches) under the held command; touchdown is the
    crossing of ``z = 0`` inside a step, located by bisection on the step.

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
        guidance.update(t, r, v)
        a_c = guidance.command(t, dt)
        y, _ = simulate(lambda _s, a=a_c: a, dt, r, v, truth, t0=t)
        if y[2] <= 0.0:
            h, y = _crossing(a_c, r, v, truth, t, dt)
            guidance.record(a_c, h)
            return _touchdown(t + h, y, guidance, landed=True)
        guidance.record(a_c, dt)
        r, v, t = y[:3], y[3:], t + dt
    return _touchdown(t, np.concatenate([r, v]), guidance, landed=False)


def _crossing(a_c, r, v, truth, t, dt, iterations: int = 60):
    """Bisect the step for the instant where the altitude reaches zero."""
    lo, hi = 0.0, dt
    y_hi = None
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        y_mid, _ = simulate(lambda _s: a_c, mid, r, v, truth, t0=t)
        if y_mid[2] > 0.0:
            lo = mid
        else:
            hi, y_hi = mid, y_mid
    if y_hi is None:
        y_hi, _ = simulate(lambda _s: a_c, hi, r, v, truth, t0=t)
    return hi, y_hi


def _touchdown(t, y, guidance: ClosedLoopGuidance, landed: bool) -> dict:
    r, v = y[:3], y[3:]
    return {
        "landed": landed, "t": float(t), "r_enu": r.tolist(), "v_enu": v.tolist(),
        "eps_r": float(np.linalg.norm(r - guidance.rf)), "eps_v": float(np.linalg.norm(v - guidance.vf)),
        **guidance.stats.summary(),
    }
