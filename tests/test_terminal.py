"""The closed loop through a delaying link, and the terminal descent, in pure numerics.

A zero-order-hold vehicle flies the true dynamics (gusts unknown to the guidance);
the command computed at state k is applied ``1 + delay`` steps later, as through a
real-time link (one step for the vehicle's latch, ``delay`` more for the link). The
guidance is told the lag (the node measures it from the vehicle's ``sp_ms`` echo)
and which command flew each step.
"""
from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from mavguide.guidance.closed_loop.law import ClosedLoopGuidance, GuidanceSettings
from mavguide.guidance.closed_loop.terminal import TerminalDescent
from mavguide.model.gusts import generate_gusts
from mavguide.model.physics import Environment
from mavguide.truth.dynamics import VECTOR, Dynamics, ThrustLaw

DT = 0.02
R0, V0 = np.array([350.0, -250.0, 8600.0]), np.array([25.0, -40.0, -380.0])


def fly_delayed(delay_steps: int, compensate: bool, truth: Environment, max_time: float = 120.0,
                r0=R0, v0=V0, settings: GuidanceSettings | None = None):
    """Touchdown state of a flight whose commands reach the vehicle ``1 + delay_steps`` steps late."""
    guidance = ClosedLoopGuidance(settings or GuidanceSettings(), Environment())
    dyn = Dynamics(truth.vehicle, truth.gusts)
    r, v, t = r0.copy(), v0.copy(), 0.0
    lag = (1 + delay_steps) * DT
    guidance.update(0.0, r, v)
    first = guidance.command(0.0, DT)
    in_flight = deque([first] * (1 + delay_steps))  # what the vehicle will hold next, oldest first
    applied = first
    highest_after_plan = None
    while t < max_time:
        # The old node knew neither the lag nor which command flew the last step.
        guidance.observe(t, r, v, applied=applied if compensate else None)
        guidance.update(t, r, v)
        a_c = guidance.command(t, DT, r, v, lead=lag) if compensate else guidance.command(t, DT)
        in_flight.append(a_c)
        applied = in_flight.popleft()
        res = dyn.step(t, r, v, DT, ThrustLaw(VECTOR, applied))
        if guidance.plan is not None and t > guidance.plan.t0 + guidance.plan.T:
            highest_after_plan = max(highest_after_plan or 0.0, float(res.r[2]))
        if res.touchdown:
            return res, guidance, highest_after_plan
        r, v, t = res.r, res.v, res.t
    return None, guidance, highest_after_plan


@pytest.mark.parametrize("delay_steps", [0, 5])  # 20 ms and 120 ms from state to command
def test_a_delaying_link_lands_softly_when_the_lag_is_compensated(delay_steps):
    truth = Environment(gusts=generate_gusts("any", 11))
    res, guidance, _ = fly_delayed(delay_steps, compensate=True, truth=truth)
    assert res is not None, "no touchdown"
    vf = np.array([0.0, 0.0, -0.1])
    assert np.linalg.norm(res.r[:2]) < 0.1 and np.linalg.norm(res.v - vf) < 0.1, (res.r, res.v)


def test_past_the_plan_the_old_held_command_climbs_away_and_the_terminal_law_lands():
    """The defect: a vehicle 1.4 m above the pad when its plan ran out (a late link) was given the
    plan's final command forever, which decelerates a descent, so it climbed away (to 40 km once).
    The terminal descent law lands it instead."""
    truth = Environment(gusts=generate_gusts("any", 11))
    guidance = ClosedLoopGuidance(GuidanceSettings(), Environment())
    guidance.update(0.0, R0, V0)
    t = guidance.plan.T + 0.1
    dyn = Dynamics(truth.vehicle, truth.gusts)

    def hold(command_of):
        r, v, tau = np.array([0.3, -0.2, 1.4]), np.array([0.0, 0.0, -0.1]), t
        for _ in range(int(20.0 / DT)):
            res = dyn.step(tau, r, v, DT, ThrustLaw(VECTOR, command_of(tau, r, v)))
            if res.touchdown:
                return res, True
            r, v, tau = res.r, res.v, res.t
        return res, False

    old, old_landed = hold(lambda tau, r, v: guidance.command(tau, DT))
    new, new_landed = hold(lambda tau, r, v: guidance.command(tau, DT, r, v))
    assert not old_landed and old.r[2] > 10.0  # 20 s later it is climbing away
    assert new_landed and abs(new.v[2] + 0.1) < 0.05 and np.hypot(*new.r[:2]) < 0.5


def test_terminal_descent_from_metres_above_the_pad_never_climbs_and_arrives_at_vf():
    """Start past the plan's end: 30 m up, drifting sideways and climbing slowly."""
    law = TerminalDescent()
    truth = Environment(gusts=generate_gusts("any", 3))
    dyn = Dynamics(truth.vehicle, truth.gusts)
    r, v, t = np.array([4.0, -3.0, 30.0]), np.array([0.5, 0.3, 0.5]), 0.0
    rf, vf = np.zeros(3), np.array([0.0, 0.0, -0.1])
    peak = r[2]
    for _ in range(20_000):
        f = truth.accel(np.array([t]), r[None, :], v[None, :])[0]
        a_c = law.command(r, v, rf, vf, f_model=f, disturbance=np.zeros(3))
        res = dyn.step(t, r, v, DT, ThrustLaw(VECTOR, a_c))
        if res.touchdown:
            break
        r, v, t = res.r, res.v, res.t
        peak = max(peak, r[2])
    assert res.touchdown
    assert peak < 30.5  # it stops the climb within a metre, then only descends
    assert abs(res.v[2] - vf[2]) < 0.05 and np.hypot(*res.v[:2]) < 0.1 and np.hypot(*res.r[:2]) < 0.5


def test_terminal_reference_velocity_is_bounded_and_always_descends():
    law = TerminalDescent()
    rng = np.random.default_rng(0)
    for _ in range(200):
        r = rng.uniform([-1e4, -1e4, 0.0], [1e4, 1e4, 1e4])
        ref = law.reference_velocity(r, np.zeros(3), np.array([0.0, 0.0, -0.1]))
        assert np.hypot(*ref[:2]) <= law.max_horizontal_speed + 1e-12
        assert -0.1 - law.max_descent_speed - 1e-12 <= ref[2] <= -0.1


def test_terminal_law_rejects_nonpositive_gains():
    with pytest.raises(ValueError, match="velocity_gain must be positive"):
        TerminalDescent(velocity_gain=0.0)
