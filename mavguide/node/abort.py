"""The node's abort when no safe landing is left (no I/O).

While the plans leave the thrust bounds (the ``infeasible`` event), :class:`AbortWatch`
asks, every :data:`CHECK_PERIOD` of scenario time, whether the hardest braking the engine
has left lands softly (:func:`~mavguide.guidance.closed_loop.braking.hardest_braking`: the
delivered thrust bound, the nominal bound times the estimated thrust gain, against the
velocity, from the estimated state). If it reaches the ground faster than the landing bound
(``LandingBounds.max_vertical_speed``), no landing is left: the node says so (an ``abort``
event naming the cause), and from then on commands the engine's whole thrust against the
velocity until touchdown. The flight then ends
with the outcome ``aborted`` and exit 8, its verdict naming the cause and the touchdown.
"""
from __future__ import annotations

from dataclasses import dataclass

from mavguide.guidance.closed_loop.braking import hardest_braking
from mavguide.node.node import GuidanceNode

__all__ = ["AbortWatch", "CHECK_PERIOD"]

CHECK_PERIOD = 0.5  # s of scenario time between two checks while the plans are infeasible


@dataclass
class AbortWatch:
    """``reason``: why the node aborted (None: it has not)."""

    reason: str | None = None
    _last_check: float = -1e9

    def check(self, node: GuidanceNode) -> None:
        guidance = node.guidance
        if self.reason is not None or guidance.infeasible is None or node.last_flight_state is None:
            return
        t, r, v = node.last_flight_state
        thrust_max = guidance.delivered_bounds().thrust_max
        if not thrust_max or t - self._last_check < CHECK_PERIOD:
            return
        self._last_check = t
        braking = hardest_braking(guidance.env, t, r, v, thrust_max, float(node.pad[2]))
        if braking.ground_speed <= node.cfg.bounds.max_vertical_speed:
            return
        gain = 1.0 if guidance.estimator is None else guidance.estimator.thrust_gain
        self.reason = (f"no safe landing left: the engine delivers {100 * gain:.0f} % of its thrust "
                       f"(at most {thrust_max:.3g} m/s^2), and braking with all of it from {r[2] - node.pad[2]:.4g} m "
                       f"at {-v[2]:.4g} m/s down meets the ground at {braking.ground_speed:.3g} m/s")
        guidance.brake()
        node.event("abort", reason=self.reason, cause="thrust_shortfall", thrust_gain=gain,
                   thrust_max_delivered=thrust_max, braking_ground_speed=braking.ground_speed)
        node.log(f"aborted: {self.reason}; braking with the whole thrust to the ground")
