"""The node under the plant's sensor faults (issue 29): a sensor off or stuck is coasted
through by the estimator, named in an event and counted in the summary; the lockstep
flight goes on. A plant process with ``--faults`` and a node process, in lockstep."""
from __future__ import annotations

import math

import pytest
from test_node_thrust_fault import fly

from mavguide.mavlink.dialect import mavlink
from mavguide.node.view import State, VehicleView


def _state(ms: int, x: float = 0.0, z: float = -100.0, vz: float = 5.0):
    return mavlink.MAVLink_local_position_ned_message(ms, x, 0.0, z, 0.0, 0.0, vz)


def test_a_partial_view_keeps_a_state_with_nan_parts_after_a_whole_one():
    view = VehicleView(partial=True)
    assert view.absorb(_state(1000, x=math.nan), 0) is None  # the first state must be whole
    assert isinstance(view.absorb(_state(1020), 1), State)
    assert isinstance(view.absorb(_state(1040, x=math.nan, vz=math.nan), 2), State)
    assert view.r_enu is not None and view.v_enu is not None
    assert math.isnan(view.r_enu[1]) and math.isnan(view.v_enu[2]) and view.r_enu[2] == 100.0  # ENU
    assert view.absorb(_state(1060, x=math.inf), 3) is None  # infinite is corrupt, not missing
    assert view.absorb(_state(1080, x=math.nan, z=-2e6), 4) is None  # what is there must be believable
    assert (view.partial_states, view.rejected) == (1, 3)


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_gps_off_for_5_s_is_coasted_through_and_named(tmp_path):
    code, lines, err = fly(tmp_path, [{"unit": "gps", "type": "off", "duration": 5, "at_altitude": 1000}])
    summary = lines[-1]
    assert code == 0 and summary["outcome"] == "landed", err[-3000:]
    assert summary["eps_r"] < 1.0 and summary["eps_v"] < 0.5
    # 5 s of 50 Hz frames without the horizontal position and the velocity, the altitude still taken
    assert summary["partial_states"] >= 240
    assert summary["measurements_missing"]["position"] >= 240 and summary["measurements_missing"]["altitude"] == 0
    # the measurement_lost / measurement_restored events, as the node logs them
    assert "the position is not measured (NaN)" in err and "the velocity is not measured (NaN)" in err
    assert "the position measurement is taken again" in err and "the velocity measurement is taken again" in err
    assert "the altitude is" not in err


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_stuck_baro_is_refused_named_and_coasted_on_the_velocity(tmp_path):
    code, lines, err = fly(tmp_path, [{"unit": "baro", "type": "stuck", "at_altitude": 2000}])
    summary = lines[-1]
    assert code == 0 and summary["outcome"] == "landed", err[-3000:]
    assert summary["eps_r"] < 1.0 and summary["eps_v"] < 0.5
    assert "the altitude is refused by the innovation gate" in err
    assert "the position is" not in err and "the velocity is" not in err
    assert summary["measurements_refused"]["altitude"] > 500  # stuck from 2 km to the ground: refused throughout
    assert "2e+03 m above the pad" not in err  # the altitude said is the estimate's, not the stuck reading
