"""The planner stays inside its tables from every state the node or ``mavguide plan`` accepts.

A spectral piece's degree is looked up in tables built for degrees up to
``_chebyshev.MAX_NODES``; a plan whose pieces asked for more read past them (compiled: heap
corruption and SIGABRT; without the JIT: IndexError). Each state here gives a plan or a clean
"no plan" (``docs/derivations.md``, "Table bounds").
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavguide.defaults import GUST_SCENARIOS, TARGET_POSITION
from mavguide.guidance.planning import _chebyshev as cheb
from mavguide.guidance.planning import _pieces as pieces
from mavguide.guidance.planning.algorithm1 import STATUS_FAILED, Plan, plan_landing, spectral_forcing
from mavguide.guidance.planning.linear import Forcing
from mavguide.launcher import child_env
from mavguide.model.gusts import generate_gusts
from mavguide.model.physics import Environment
from mavguide.node.view import MAX_POSITION, MAX_SPEED
from mavguide.truth import _rk4

#: ``mavguide plan`` arguments whose default (spectral) plans asked for degrees 68..188.
CLI_CASES = [
    ["--r0", "50000", "0", "9000", "--v0", "0", "0", "-50"],
    ["--r0", "0", "0", "20000", "--v0", "0", "0", "-2000"],
    ["--r0", "0", "0", "1000", "--v0", "0", "0", "-50", "--vf", "0", "0", "1e4"],
]

#: Plain states (r0, v0; default target, calm air) inside the node's sanity box that raised
#: IndexError without the JIT (degrees 68 to 94 asked of the tables).
PLAIN_STATES = [
    ([-449.11787779912305, -768.6594970898302, 560.7092527582], [48.68082242526289, -1043.4320164441885,
                                                                 -1803.4981814659043]),
    ([-1081.5025425239276, 354.77897821128823, 161.2046330610307], [362.62411283459727, -1336.0988277547194,
                                                                    -1176.3494674827946]),
    ([-14095.168623185313, -59505.48511958122, 12727.69153316804], [-0.024709270823482742, -0.10594761600079693,
                                                                    -0.06766085217101002]),
    ([782959.273874933, 534473.0768695, 35998.51435656231], [224.5761740033656, 229.0380125808561,
                                                             -173.5644566324874]),
    ([-29643.900195359212, -779.131137443298, 27200.96049208313], [-177.6536260714057, 72.46405240228,
                                                                   163.9782487321655]),
    ([44396.1258331403, -18358.37787019119, 7150.514161978736], [-30.045789055771923, 79.82586263368134,
                                                                 -37.09054837853524]),
    ([50000.0, 0.0, 9000.0], [0.0, 0.0, -50.0]),
    ([0.0, 0.0, 20000.0], [0.0, 0.0, -2000.0]),
]

_NO_JIT_SCRIPT = """
import json, sys, warnings
import numpy as np
warnings.simplefilter("ignore")  # the ISA model above its range: NaN, which the planner reports
from mavguide.defaults import TARGET_POSITION, TARGET_VELOCITY
from mavguide.guidance.planning.algorithm1 import plan_landing
from mavguide.model.physics import Environment
out = []
for r0, v0 in json.loads(sys.argv[1]):
    plan = plan_landing(r0, v0, np.array(TARGET_POSITION), np.array(TARGET_VELOCITY), Environment())
    degrees = np.diff(np.flatnonzero(np.r_[True, ~(plan.forcing.t[1:] > plan.forcing.t[:-1]), True])) - 1
    out.append({"status": plan.status, "message": plan.message, "degree": int(degrees.max())})
print(json.dumps(out))
"""


#: A fresh numba cache (the CI's bounds-checked run) compiles the planner in the first child: minutes
#: on a loaded machine.
COLD_COMPILE_TIMEOUT = 900


@pytest.mark.integration
@pytest.mark.timeout(COLD_COMPILE_TIMEOUT)
@pytest.mark.parametrize("args", CLI_CASES, ids=["far-9km", "fast-20km", "vf-up-1e4"])
def test_mavguide_plan_gives_a_plan_or_a_clean_no_plan(args):
    proc = subprocess.run([sys.executable, "-m", "mavguide", "plan", *args, "--json"], env=child_env(),
                          capture_output=True, text=True, timeout=COLD_COMPILE_TIMEOUT)
    assert proc.returncode in (0, 1), f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    assert "Traceback" not in proc.stderr and "free()" not in proc.stderr, proc.stderr[-2000:]
    result = json.loads(proc.stdout)
    assert result["success"] == (proc.returncode == 0)
    if not result["success"]:
        assert result["status"] == STATUS_FAILED and result["message"]


@pytest.mark.integration
@pytest.mark.timeout(COLD_COMPILE_TIMEOUT)
def test_states_that_overran_the_tables_plan_or_fail_cleanly_without_the_jit():
    """Without the JIT numpy checks every index: the plans are refused cleanly, each piece's
    degree within the tables."""
    proc = subprocess.run([sys.executable, "-c", _NO_JIT_SCRIPT, json.dumps(PLAIN_STATES)],
                          env={**child_env(), "NUMBA_DISABLE_JIT": "1"}, capture_output=True, text=True,
                          timeout=COLD_COMPILE_TIMEOUT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(proc.stdout)
    assert len(results) == len(PLAIN_STATES)
    for result in results:
        assert result["status"] in (0, 1, STATUS_FAILED) and result["message"]
        assert result["degree"] <= cheb.MAX_NODES


def test_node_count_never_exceeds_the_tables():
    for length in (0.5, 45.0, 290.0, 300.0, 1165.0, 1e4, 1e6, 1e12, math.inf, math.nan):
        for refine in (-1, 0, 1, 5, 40, 10_000):
            n = pieces.node_count(length, refine)
            assert 2 <= n <= cheb.MAX_NODES, (length, refine, n)
    # Below the cap the coarse grid is still half the degree.
    assert pieces.node_count(1000.0, -1) == 60 and pieces.node_count(1000.0, 0) == cheb.MAX_NODES


def test_a_spectral_forcing_of_a_higher_degree_than_the_tables_is_refused():
    t = 0.5 * (1.0 - np.cos(np.pi * np.arange(cheb.MAX_NODES + 2) / (cheb.MAX_NODES + 1)))
    with pytest.raises(ValueError, match="at most 65 nodes"):
        spectral_forcing(t, np.zeros((t.size, 3)))
    with pytest.raises(ValueError, match="at most 65 nodes"):
        Forcing(t, *(np.zeros((t.size, 3)) for _ in range(4)), "spectral")
    with pytest.raises(ValueError, match="K >= 1 nodes"):
        spectral_forcing(np.empty(0), np.empty((0, 3)))
    with pytest.raises(ValueError, match="K >= 1 nodes"):
        Forcing.from_samples(np.linspace(0.0, 1.0, 10), np.zeros((5, 3)))
    ok = spectral_forcing(t[:-1], np.ones((t.size - 1, 3)))  # degree MAX_NODES: the largest held
    assert ok.at_time(0.25)[1] == pytest.approx(np.full(3, 0.25), abs=1e-12)


def test_the_rk4_truth_with_a_nan_end_stops_at_the_last_gust_row():
    gusts = generate_gusts("any", 3)
    env = Environment(gusts=gusts)
    status, *_ = _rk4.run(0.0, np.array([0.0, 0.0, 100.0]), np.zeros(3), math.nan, _rk4.K_COAST, np.zeros(3),
                          np.zeros(3), 0.0, 0.0, 0.01, gusts.t, gusts.w, env.params, False)
    assert status == _rk4.S_NON_FINITE


def _vector(limit: float, positive_z: bool = False):
    """A direction (z up if asked) times a magnitude log-uniform in ``[1e-2, limit]``: every scale
    of the box, where uniform components would almost all be near its edge."""
    unit = st.floats(-1.0, 1.0)
    direction = st.tuples(unit, unit, st.floats(1e-3, 1.0) if positive_z else unit).map(np.array)
    return st.tuples(direction, st.floats(-2.0, math.log10(limit))).map(
        lambda x: x[0] * min(10.0 ** x[1] / max(float(np.linalg.norm(x[0])), 1e-300), limit))


#: Target velocities: the range a landing uses, and any finite number (``mavguide plan --vf``).
_TARGET_VELOCITY = st.one_of(_vector(MAX_SPEED), st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 3)
                             .map(np.array))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(r0=_vector(MAX_POSITION, positive_z=True), v0=_vector(MAX_SPEED), vf=_TARGET_VELOCITY,
       wind=st.sampled_from(GUST_SCENARIOS), seed=st.integers(0, 20), t0=st.sampled_from([0.0, 37.5, 9.9e5]))
def test_plans_from_the_whole_sanity_box_are_plans_or_clean_no_plans(r0, v0, vf, wind, seed, t0):
    """From any state the node believes (its sanity box, above the pad) to any target velocity:
    a plan or a clean failure, and a warm replan from a plan likewise (the node's replans)."""
    env = Environment(gusts=generate_gusts(wind, seed))
    rf = np.array(TARGET_POSITION)
    plan = plan_landing(r0, v0, rf, vf, env, t0=t0)
    _check(plan)
    if plan.success:
        for dt in (0.3, 0.5 * plan.T):
            r, v = plan.predicted_state(dt)
            _check(plan_landing(r[0] + 1.0, v[0], rf, vf, env, t0=t0 + dt, warm_start=plan))


def _check(plan: Plan) -> None:
    assert plan.message
    if plan.success:
        assert np.isfinite(plan.T) and plan.T > 0.0
        assert int(np.max(pieces.runs(plan.forcing.t)[1])) <= cheb.MAX_NODES
    else:
        assert plan.status == STATUS_FAILED and math.isnan(plan.T)
