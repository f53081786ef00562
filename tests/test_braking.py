"""Whether a landing is left (guidance/closed_loop/braking.py): the hardest braking of the descent
against an independent integration, and a slow vehicle that can hover is never given up."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavguide.guidance.closed_loop.braking import hardest_braking
from mavguide.model.physics import Environment


def _ground_speed_by_scipy(env: Environment, r0, v0, thrust_max: float) -> float:
    """The same law (the whole thrust straight up) integrated by scipy's RK45 to the ground."""
    def rhs(t, y):
        a = env.accel(np.array([t]), y[None, :3], y[None, 3:])[0] + np.array([0.0, 0.0, thrust_max])
        return np.concatenate([y[3:], a])

    def ground(t, y):
        return y[2]
    ground.terminal, ground.direction = True, -1
    out = solve_ivp(rhs, (0.0, 600.0), np.concatenate([r0, v0]), events=ground, rtol=1e-10, atol=1e-10)
    return abs(out.y_events[0][0][5])


def test_a_thrust_short_of_braking_meets_the_ground_at_the_speed_an_independent_integration_gives():
    env = Environment()
    r0, v0 = np.array([100.0, -50.0, 2000.0]), np.array([10.0, -5.0, -150.0])
    braking = hardest_braking(env, 0.0, r0, v0, 11.6, 0.0)  # 55 % of 21 m/s^2: 1.8 above gravity
    assert braking.stop_height is None
    assert braking.ground_speed == pytest.approx(_ground_speed_by_scipy(env, r0, v0, 11.6), rel=2e-3)
    assert braking.ground_speed > 2.0


def test_a_slow_vehicle_that_can_hover_always_has_a_landing_left():
    """A quadrotor at 30 m, 1.3 m/s down and 2 m/s sideways with 13.8 m/s^2 of thrust stops above
    the ground (thrust against its mostly sideways velocity would have let it fall at 2.8 m/s)."""
    braking = hardest_braking(Environment(), 0.0, np.array([15.0, -20.0, 30.0]), np.array([1.5, -1.3, -1.3]),
                              13.8, 0.0)
    assert braking.ground_speed == 0.0 and braking.stop_height is not None and braking.stop_height > 29.0
