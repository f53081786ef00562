"""What the node says of the guidance's health as it changes: the plans' feasibility and the
measured sources the estimator has lost (no I/O).

Each change is said once, as an event (and a log line): ``infeasible`` / ``feasible`` when
the plans leave the thrust bounds and come back; ``measurement_lost`` when a source of the
state (``position``, ``altitude``, ``velocity``: see
:mod:`~mavguide.guidance.closed_loop.estimator`) is missing or refused frame after frame,
naming it and why, and ``measurement_restored`` when the estimator takes it again;
``thrust_shortfall`` when the estimated thrust gain (delivered per commanded,
:attr:`~mavguide.guidance.closed_loop.estimator.StateEstimator.thrust_gain`) first leaves
1 by more than :data:`GAIN_TOLERANCE`, with the gain and the bound on the thrust delivered
that the plans are then made within.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.guidance.closed_loop.law import ClosedLoopGuidance

__all__ = ["Health"]

#: How far the thrust gain may be from 1 before a shortfall (or excess) is said: a realistic
#: engine's scale error is a few percent.
GAIN_TOLERANCE = 0.1
WHY = {"missing": "not measured (NaN)", "refused": "refused by the innovation gate"}


@dataclass
class Health:
    """The last said state; :meth:`changes` returns what is new since."""

    infeasible: bool = False
    lost: dict[str, str] = field(default_factory=dict)  # source -> missing / refused, as said
    gain_said: bool = False

    def changes(self, guidance: ClosedLoopGuidance) -> list[tuple[str, dict, str | None]]:
        """``(event, fields, log line or None)`` of each change."""
        out: list[tuple[str, dict, str | None]] = []
        excess = guidance.infeasible
        if (excess is not None) != self.infeasible:
            self.infeasible = excess is not None
            out.append(("infeasible", {"excess": excess},
                        f"no landing inside the thrust bounds: the plan exceeds them by {excess:.3g} m/s^2 "
                        "(the engine clips it)") if excess is not None else ("feasible", {}, None))
        gain = 1.0 if guidance.estimator is None else guidance.estimator.thrust_gain
        if not self.gain_said and abs(gain - 1.0) > GAIN_TOLERANCE:
            self.gain_said = True
            bound = guidance.delivered_bounds().thrust_max or None
            out.append(("thrust_shortfall", {"thrust_gain": gain, "thrust_max_delivered": bound},
                        f"the engine delivers {100 * gain:.0f} % of the thrust commanded: commands scaled by "
                        f"1/{gain:.3f}, plans made within {'no bound' if bound is None else f'{bound:.3g} m/s^2'}"))
        lost = {} if guidance.estimator is None else guidance.estimator.lost
        for source, why in lost.items():
            if self.lost.get(source) != why:
                out.append(("measurement_lost", {"source": source, "reason": why},
                            f"the {source} is {WHY[why]}: the estimator coasts it on the model"))
        for source in self.lost.keys() - lost.keys():
            out.append(("measurement_restored", {"source": source}, f"the {source} measurement is taken again"))
        self.lost = dict(lost)
        return out
