"""``mavguide compile``: compile the kernels a landing uses, once, showing each step.

numba compiles each kernel on its first use and keeps the machine code (``mavguide.model.jit``):
without this step the first landing after an install spends most of its wall time compiling.
``make venv`` runs it after the install, so the first ``make demo`` loads the kernels instead.
It flies, in this process, what a landing runs: the planner's first plan, then one closed-loop
landing of the demo's initial state through gusts (bounded plans, the state estimator, the
true dynamics the plant integrates).
"""
from __future__ import annotations

import argparse
import sys
import time

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mavguide compile", description="Compile (or load) every kernel a landing uses, showing each step.")
    return parser


def _planner() -> None:
    from mavguide.guidance.planning.algorithm1 import warm_up

    warm_up()


def _landing(profile_name: str) -> None:
    """One closed-loop landing of the demo's initial state through gusts, for the guidance a node
    flying this profile uses, the true dynamics the plant integrates."""
    import numpy as np

    from mavguide.cli.node import guidance_knowledge
    from mavguide.defaults import DEMO_R0, DEMO_V0, WIND_MODEL
    from mavguide.guidance.closed_loop.law import ClosedLoopGuidance, GuidanceSettings, fly
    from mavguide.model.gusts import generate_gusts
    from mavguide.model.physics import Environment
    from plant_sim.profile import PRESETS

    estimator, engine = guidance_knowledge(PRESETS[profile_name])
    settings = GuidanceSettings(estimator=estimator, engine=engine)
    guidance = ClosedLoopGuidance(settings, Environment(wind_model=WIND_MODEL))
    truth = Environment(gusts=generate_gusts("any", seed=1), wind_model=WIND_MODEL)
    fly(np.array(DEMO_R0), np.array(DEMO_V0), truth, guidance, max_time=120.0)


def _bounded_search() -> None:
    from mavguide.guidance.closed_loop import background

    background.warm_up()


STEPS = (("the planner's first plan", _planner),
         ("a multicopter's bounded-plan search", _bounded_search),
         ("a landing of the ideal vehicle (the demo's)", lambda: _landing("ideal")),
         ("a landing of the realistic vehicle (bounded plans, state estimator)", lambda: _landing("realistic")))


def main(argv: list[str] | None = None) -> int:
    _parser().parse_args(argv)
    import os

    from mavguide.model.jit import cache_dir

    folder = os.environ.get("NUMBA_CACHE_DIR") or cache_dir()
    print(f"mavguide compile: kernels in {folder}", file=sys.stderr, flush=True)
    began = time.perf_counter()
    for label, step in STEPS:
        start = time.perf_counter()
        print(f"mavguide compile: {label} ...", end="", file=sys.stderr, flush=True)
        step()
        print(f" {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)
    print(f"mavguide compile: done in {time.perf_counter() - began:.1f} s", file=sys.stderr)
    return 0
