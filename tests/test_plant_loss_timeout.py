"""The setpoint-loss failsafe and the offboard entry check against the clocks, with a real
plant process and a pymavlink sender on real UDP sockets.

In real-time mode a setpoint gap is a loss only when it exceeds COM_OF_LOSS_T in both sim
time and wall time: at ``--speedup 5`` a loaded machine's gaps of 0.3-0.5 s of wall time
(the sender's, or the plant's own when it is not scheduled) are no loss, a sender that
really stops is; at speed 1 the timeout is 1 s of wall time, as in PX4.
"""
from __future__ import annotations

import os
import signal
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from support.plant import PlantClient, PlantProcess

pytestmark = pytest.mark.timeout(60)

OFFBOARD_MODE = 6 << 16
HOLD_MODE = (4 << 16) | (3 << 24)
HOVER = (0.0, 0.0, 0.0)  # a_sp = 0 cancels g0: at rest the vehicle stays where it is
AT_REST = ["--r0", "0", "0", "1000", "--v0", "0", "0", "0"]
CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL


@pytest.fixture
def launch():
    """A plant (real subprocess) at rest 1 km up and a client on its offboard link."""
    running = []

    def _launch(*args):
        plant = PlantProcess([*AT_REST, *args])
        off = PlantClient(plant.offboard_port)
        running.append((plant, off))
        plant.start()
        assert off.recv("HEARTBEAT", 30.0) is not None, plant.stderr()  # a loaded machine starts it slowly
        return plant, off

    yield _launch
    for plant, off in running:
        if plant.proc is not None and plant.proc.poll() is None:
            os.kill(plant.proc.pid, signal.SIGCONT)  # a test that failed while the plant was stopped
        plant.stop()
        off.close()
        plant._dir.cleanup()


def stream(client, duration: float, rate: float = 25.0) -> list:
    """Hover setpoints at ``rate`` (wall Hz) for ``duration`` wall seconds; what came back."""
    got, end = [], time.monotonic() + duration
    while time.monotonic() < end:
        client.setpoint(0, HOVER)
        got += client.collect(1.0 / rate)
    return got


def failsafes(msgs) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT" and m.severity == CRITICAL]


def take_off(client, rate: float = 25.0) -> None:
    """Offboard (the stream already running) and armed: in flight, hovering."""
    stream(client, 0.6, rate)
    client.setpoint(0, HOVER)
    ack = client.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
    client.setpoint(0, HOVER)
    assert client.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink2.MAV_RESULT_ACCEPTED
    hb = client.recv("HEARTBEAT", 2.0, lambda m: m.system_status == mavlink2.MAV_STATE_ACTIVE)
    assert hb is not None and hb.custom_mode == OFFBOARD_MODE


def wall_to_failsafe(client, limit: float) -> float:
    """Setpoints stop now: the wall seconds until the failsafe's STATUSTEXT (inf if none)."""
    t_stop = time.monotonic()
    text = client.recv("STATUSTEXT", limit, lambda m: m.severity == CRITICAL)
    return time.monotonic() - t_stop if text is not None and "Failsafe" in text.text else float("inf")


def still_offboard(client) -> None:
    """The next HEARTBEAT says offboard and active; setpoints keep streaming while it is awaited
    (the heartbeat is 1 Hz of wall time, the loss timeout 1 s: a silent wait would trip it)."""
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        client.setpoint(0, HOVER)
        got = client.collect(0.04)
        assert failsafes(got) == []
        beats = [m for m in got if m.get_type() == "HEARTBEAT"]
        if beats:
            assert beats[0].custom_mode == OFFBOARD_MODE and beats[0].system_status == mavlink2.MAV_STATE_ACTIVE
            return
    raise AssertionError("no HEARTBEAT for 3 s")


def test_speedup_wall_gaps_are_no_loss_and_a_stopped_sender_is(launch):
    """x5: gaps of 0.3-0.5 s wall (1.5-2.5 s sim) keep offboard; stopping trips the failsafe
    after about 1 s wall (not 0.2 s: the timeout is not merely sim time)."""
    plant, off = launch("--speedup", "5")
    take_off(off)
    got = []
    for gap in (0.3, 0.4, 0.5, 0.35, 0.45):
        got += stream(off, 0.2)
        got += off.collect(gap)  # silence, as on a loaded machine
    got += stream(off, 0.2)
    assert failsafes(got) == [], plant.stderr()
    still_offboard(off)
    stream(off, 0.3)
    elapsed = wall_to_failsafe(off, 5.0)
    assert 0.9 < elapsed < 2.0, (elapsed, plant.stderr())
    hb = off.recv("HEARTBEAT", 2.0)
    assert hb.custom_mode == HOLD_MODE and hb.system_status == mavlink2.MAV_STATE_CRITICAL


def test_speedup_entry_takes_a_stream_over_2_hz_of_wall_time(launch):
    """x5: a 6 Hz (wall) stream is 1.2 Hz of sim time; the entry check counts 0.5 s of either clock."""
    plant, off = launch("--speedup", "5")
    take_off(off, rate=6.0)


def test_speedup_plant_not_scheduled_is_no_loss(launch):
    """x5: the plant itself stopped for 0.4 s wall (its backlog 2 s sim) while the setpoints
    keep coming: catching up, it takes them, no failsafe."""
    plant, off = launch("--speedup", "5")
    take_off(off)
    got = stream(off, 0.3)
    for _ in range(3):
        os.kill(plant.proc.pid, signal.SIGSTOP)
        got += stream(off, 0.4)
        os.kill(plant.proc.pid, signal.SIGCONT)
        got += stream(off, 0.4)
    assert failsafes(got) == [], plant.stderr()
    still_offboard(off)


def test_real_time_gap_of_1_5_s_is_loss_after_1_s(launch):
    """x1: a 0.6 s gap keeps offboard; a 1.5 s gap trips the failsafe 1 s (wall) after the stop."""
    plant, off = launch()
    take_off(off)
    got = stream(off, 0.3) + off.collect(0.6) + stream(off, 0.3)
    assert failsafes(got) == [], plant.stderr()
    still_offboard(off)
    stream(off, 0.3)
    elapsed = wall_to_failsafe(off, 1.5)
    assert 0.9 < elapsed < 1.5, (elapsed, plant.stderr())
