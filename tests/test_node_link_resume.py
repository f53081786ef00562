"""The node takes the vehicle back after the offboard link was lost (issue 29): the plant's
``mavlink_signal off`` fault drops every datagram for 1.5 s, the vehicle's setpoint-loss
failsafe (COM_OF_LOSS_T, 1 s) holds; once the link is back the node re-enters offboard,
replans from the measured state and lands. A plant process with ``--faults`` and a node
process, in lockstep."""
from __future__ import annotations

import pytest
from test_node_thrust_fault import fly

LINK_LOST = [{"unit": "mavlink_signal", "type": "off", "duration": 1.5, "at_altitude": 1000}]


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_after_the_link_is_back_the_node_reenters_offboard_and_lands(tmp_path):
    code, lines, err = fly(tmp_path, LINK_LOST, node_args=["--take-back"])
    summary = lines[-1]
    assert code == 0 and summary["outcome"] == "landed", err[-3000:]
    assert summary["eps_r"] < 1.0 and summary["eps_v"] < 0.5
    assert summary["offboard_resumes"] == 1 and summary["failsafe"] is True
    assert "taking it back into offboard" in err and "back in offboard" in err
    # the failsafe's hold flew the vehicle, not the node's commands: no engine fault is read from it
    assert "of the thrust commanded" not in err, err[-3000:]


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_without_take_back_a_lost_link_ends_the_flight_honestly(tmp_path):
    """The default: the vehicle's failsafe is the vehicle's (or its pilot's) decision; exit 5, not landed."""
    code, lines, err = fly(tmp_path, LINK_LOST)
    assert code == 5 and "taking it back" not in err, err[-3000:]
