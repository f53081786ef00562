"""The closed-loop law flown on the true dynamics (no I/O): errors, energy, robustness."""
import numpy as np
import pytest

from mavguide.guidance.closed_loop.law import ClosedLoopGuidance, GuidanceSettings, fly
from mavguide.guidance.planning.algorithm1 import plan_landing
from mavguide.model.gusts import generate_gusts
from mavguide.model.physics import Environment

R0, V0 = np.array([400.0, -300.0, 8800.0]), np.array([40.0, -20.0, -420.0])
RF, VF = np.zeros(3), np.array([0.0, 0.0, -0.1])


def test_unknown_gusts_are_rejected_and_energy_matches_the_oracle_plan():
    truth = Environment(gusts=generate_gusts("any", 11))
    guidance = ClosedLoopGuidance(GuidanceSettings(), Environment())  # gusts unknown
    out = fly(R0, V0, truth, guidance)
    assert out["landed"] and out["plan_failures"] == 0
    assert out["eps_r"] < 1e-3 and out["eps_v"] < 5e-3
    oracle = plan_landing(R0, V0, RF, VF, truth)
    assert out["energy"] == pytest.approx(oracle.cost, rel=1e-3)
    assert out["t"] == pytest.approx(oracle.T, abs=0.05)


def test_observer_is_what_rejects_the_gusts():
    truth = Environment(gusts=generate_gusts("any", 12))
    blind = fly(R0, V0, truth, ClosedLoopGuidance(GuidanceSettings(observer_gain=0.0), Environment()))
    seeing = fly(R0, V0, truth, ClosedLoopGuidance(GuidanceSettings(), Environment()))
    assert blind["landed"] and seeing["landed"]
    assert seeing["eps_v"] < 0.2 * blind["eps_v"]


def test_frozen_plan_stops_replanning_near_the_end():
    truth = Environment()
    settings = GuidanceSettings(freeze_tgo=3.0, replan_rate=5.0)
    guidance = ClosedLoopGuidance(settings, Environment())
    out = fly(R0, V0, truth, guidance)
    # Replans every 0.2 s until 3 s to go: about (T - 3) * 5 + 1 of them.
    assert out["plans"] == pytest.approx((out["t"] - 3.0) * 5.0 + 1, abs=2)
    assert out["landed"] and out["eps_r"] < 1e-2


def test_settings_are_validated():
    with pytest.raises(ValueError):
        GuidanceSettings(replan_rate=0.0)
    with pytest.raises(ValueError):
        GuidanceSettings(freeze_tgo=-1.0)
    with pytest.raises(ValueError):
        GuidanceSettings(observer_gain=1.5)
    with pytest.raises(RuntimeError):
        ClosedLoopGuidance(GuidanceSettings(), Environment()).command(0.0, 0.02)


def test_a_failed_replan_keeps_the_last_good_plan():
    guidance = ClosedLoopGuidance(GuidanceSettings(), Environment())
    first = guidance.update(0.0, R0, V0)
    assert first.success and guidance.plan is first
    # A corrupt state (above the ISA model's range: f is NaN) makes the replan fail.
    failed = guidance.update(1.0, [0.0, 0.0, 60_000.0], V0)
    assert failed is not None and not failed.success
    assert guidance.plan is first and guidance.stats.plan_failures == 1
    assert "finite" in guidance.stats.last_failure
    assert np.all(np.isfinite(guidance.command(1.0, 0.02)))


def test_touchdown_of_the_closed_loop_agrees_between_truth_methods():
    truth = Environment(gusts=generate_gusts("any", 13))
    out = [fly(R0, V0, truth, ClosedLoopGuidance(GuidanceSettings(), Environment()), method=m)
           for m in ("rk4", "dop853")]
    assert out[0]["landed"] and out[1]["landed"]
    # Measured: 1e-13 s, 1e-14 m, 5e-12 m/s.
    assert abs(out[0]["t"] - out[1]["t"]) <= 1e-10
    assert np.max(np.abs(np.subtract(out[0]["r_enu"], out[1]["r_enu"]))) <= 1e-10
    assert out[0]["eps_v"] == pytest.approx(out[1]["eps_v"], abs=1e-9)
