"""What the node says of the guidance's health as it changes: the plans' feasibility and the
measured sources the estimator has lost (no I/O).

Each change is said once, as an event (and a log line): ``infeasible`` / ``feasible`` when
the plans leave the thrust bounds and come back; ``measurement_lost`` when a source of the
state (``position``, ``altitude``, ``velocity``: see
:mod:`~mavguide.guidance.closed_loop.estimator`) is missing or refused frame after frame,
naming it and why, and ``measurement_restored`` when the estimator takes it again.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from mavguide.guidance.closed_loop.law import ClosedLoopGuidance

__all__ = ["Health"]

WHY = {"missing": "not measured (NaN)", "refused": "refused by the innovation gate"}


@dataclass
class Health:
    """The last said state; :meth:`changes` returns what is new since."""

    infeasible: bool = False
    lost: dict[str, str] = field(default_factory=dict)  # source -> missing / refused, as said

    def changes(self, guidance: ClosedLoopGuidance) -> list[tuple[str, dict, str | None]]:
        """``(event, fields, log line or None)`` of each change."""
        out: list[tuple[str, dict, str | None]] = []
        excess = guidance.infeasible
        if (excess is not None) != self.infeasible:
            self.infeasible = excess is not None
            out.append(("infeasible", {"excess": excess},
                        f"no landing inside the thrust bounds: the plan exceeds them by {excess:.3g} m/s^2 "
                        "(the engine clips it)") if excess is not None else ("feasible", {}, None))
        lost = {} if guidance.estimator is None else guidance.estimator.lost
        for source, why in lost.items():
            if self.lost.get(source) != why:
                out.append(("measurement_lost", {"source": source, "reason": why},
                            f"the {source} is {WHY[why]}: the estimator coasts it on the model"))
        for source in self.lost.keys() - lost.keys():
            out.append(("measurement_restored", {"source": source}, f"the {source} measurement is taken again"))
        self.lost = dict(lost)
        return out
