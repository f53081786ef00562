"""Guidance: the closed forms, Algorithm 1, the closed-loop law and the terminal descent."""
from mavguide.guidance.algorithm1 import Plan, PlanOptions, plan_landing, warm_up
from mavguide.guidance.closed_loop import ClosedLoopGuidance, GuidanceSettings, fly
from mavguide.guidance.terminal import TerminalDescent

__all__ = ["ClosedLoopGuidance", "GuidanceSettings", "Plan", "PlanOptions", "TerminalDescent", "fly",
           "plan_landing", "warm_up"]
