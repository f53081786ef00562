"""A plan as the node publishes it on the telemetry's plan topic (pure, no I/O)."""
from __future__ import annotations

import numpy as np

from mavguide.guidance.planning.algorithm1 import Plan

__all__ = ["plan_fields"]


def plan_fields(plan: Plan, t: float, time_boot_ms: int) -> dict:
    """The plan made at scenario time ``t`` (the vehicle's clock at ``time_boot_ms``): its outcome, cost,
    and for a plan made its final time, coefficients and the end-point change still possible."""
    fields = {"t": time_boot_ms / 1000.0, "scenario_t": t, "success": plan.success, "message": plan.message,
              "iterations": plan.iterations, "compute_s": plan.compute_s}
    if plan.success:
        # How far the last iteration moved the end point: what further iterations
        # could still change (the plan's own model lands exactly).
        size = np.linalg.norm(plan.a0) + np.linalg.norm(plan.a1) * plan.T
        predicted = float(plan.change_history[-1] * size * plan.T**2 / 2) if plan.iterations > 1 else None
        fields.update({"T": plan.T, "time_to_go": plan.T, "T_final": t + plan.T, "a0": plan.a0.tolist(),
                       "a1": plan.a1.tolist(), "cost": plan.cost, "eps": {"eps_r": predicted}})
    return fields
