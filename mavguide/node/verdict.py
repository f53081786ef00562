"""The flight's verdict: landed, crashed or not landed, and where each figure came from (no I/O).

Two witnesses of the touchdown: the vehicle's own report (``td_*`` values, the true
state at the crossing of the pad's height) and the node's last measured state
before it. Either can be missing (a lossy link, a vehicle that reports nothing),
and the report can be wrong; so the touchdown speeds are taken from the report
when it has them, checked against the node's measurement, and the verdict is the
worse of the two whenever they disagree.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from mavguide.node.config import LandingBounds

__all__ = ["Touchdown", "Verdict", "judge", "LANDED", "CRASHED", "NOT_LANDED", "ABORTED"]

LANDED, CRASHED, NOT_LANDED = "landed", "crashed", "not landed"
ABORTED = "aborted"  # no safe landing was left: the node braked to the ground (mavguide.node.abort)

#: How far the vehicle's report may be from the node's measurement (m/s, m) before
#: it is not believed: one step of the vehicle at a few g, plus float32 rounding.
SPEED_SLACK = 1.0
DISTANCE_SLACK = 1.0


@dataclass(frozen=True)
class Touchdown:
    """One witness's account of the touchdown (speeds in m/s, distance in m)."""

    t: float | None
    vertical_speed: float
    horizontal_speed: float
    distance: float  # horizontally from the target
    eps_r: float
    eps_v: float

    @classmethod
    def from_state(cls, t, r, v, rf, vf) -> Touchdown:
        r, v, rf, vf = (np.asarray(x, dtype=float) for x in (r, v, rf, vf))
        return cls(t=None if t is None else float(t), vertical_speed=abs(float(v[2])),
                   horizontal_speed=float(np.hypot(v[0], v[1])), distance=float(np.hypot(*(r[:2] - rf[:2]))),
                   eps_r=float(np.linalg.norm(r - rf)), eps_v=float(np.linalg.norm(v - vf)))

    @classmethod
    def from_report(cls, report: dict) -> Touchdown | None:
        """The vehicle's ``td_*`` values, if the report is complete enough to judge by."""
        needed = ("td_vz", "td_vh", "td_rh", "td_eps_r", "td_eps_v")
        if not all(name in report for name in needed):
            return None
        return cls(t=report.get("td_t"), vertical_speed=abs(report["td_vz"]), horizontal_speed=report["td_vh"],
                   distance=report["td_rh"], eps_r=report["td_eps_r"], eps_v=report["td_eps_v"])

    def within(self, bounds: LandingBounds) -> bool:
        return (self.vertical_speed <= bounds.max_vertical_speed
                and self.horizontal_speed <= bounds.max_horizontal_speed and self.distance <= bounds.max_distance)

    def agrees_with(self, other: Touchdown) -> bool:
        return (abs(self.vertical_speed - other.vertical_speed) <= SPEED_SLACK
                and abs(self.horizontal_speed - other.horizontal_speed) <= SPEED_SLACK
                and abs(self.distance - other.distance) <= DISTANCE_SLACK)


@dataclass(frozen=True)
class Verdict:
    """The outcome and the touchdown figures it rests on."""

    outcome: str
    touchdown: Touchdown | None
    source: str  # "vehicle", "node", "node (the vehicle's report disagrees)", "none"
    reason: str

    @property
    def landed(self) -> bool:
        return self.outcome == LANDED

    def fields(self) -> dict:
        td = asdict(self.touchdown) if self.touchdown is not None else {}
        return {"outcome": self.outcome, "landed": self.landed, "verdict_reason": self.reason,
                "eps_source": self.source, "t_touchdown": td.get("t"), "eps_r": td.get("eps_r"),
                "eps_v": td.get("eps_v"), "touchdown_vertical_speed": td.get("vertical_speed"),
                "touchdown_horizontal_speed": td.get("horizontal_speed"), "touchdown_distance": td.get("distance")}


def judge(touched_down: bool, report: Touchdown | None, measured: Touchdown | None,
          bounds: LandingBounds) -> Verdict:
    """The verdict of a flight that ended (``touched_down``: the vehicle says it is on the ground)."""
    if not touched_down:
        return Verdict(NOT_LANDED, measured, "node" if measured else "none", "no touchdown")
    if report is not None and (measured is None or report.agrees_with(measured)):
        witness, source = report, "vehicle"
    elif report is not None and measured is not None:
        # Believe the worse account: a report of a soft landing must not hide a hard one.
        if not measured.within(bounds):
            witness, source = measured, "node (the vehicle's report disagrees)"
        else:
            witness, source = report, "vehicle (the node's measurement disagrees)"
    elif measured is not None:
        witness, source = measured, "node (no touchdown report from the vehicle)"
    else:
        return Verdict(CRASHED, None, "none", "touchdown with no figures to judge it by")
    if witness.within(bounds):
        return Verdict(LANDED, witness, source, "within the landing bounds")
    return Verdict(CRASHED, witness, source,
                   f"touchdown at {witness.vertical_speed:.3g} m/s down, {witness.horizontal_speed:.3g} m/s "
                   f"sideways, {witness.distance:.3g} m from the target (bounds {bounds.max_vertical_speed:g}, "
                   f"{bounds.max_horizontal_speed:g} m/s, {bounds.max_distance:g} m)")
