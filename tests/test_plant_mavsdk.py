"""MAVSDK (the native ``mavsdk`` package from the index) flies plant_sim like a PX4 vehicle:
it sees a healthy PX4 autopilot with GPS, reads typed parameters, arms, starts offboard and lands
with ``set_acceleration_ned`` driven by mavguide's own closed-loop guidance."""
from __future__ import annotations

import json
import queue
import time

import numpy as np
import pytest

from mavguide.guidance.closed_loop import ClosedLoopGuidance, GuidanceSettings
from mavguide.model.frames import control_to_setpoint_ned, ned_to_enu
from mavguide.model.physics import Environment
from plant_sim.harness import PlantProcess

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import AccelerationNed, Offboard  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

pytestmark = [pytest.mark.timeout(240), pytest.mark.integration]

DT = 0.02  # the plant's step at 50 Hz


def connect(port: int):
    """A MAVSDK ground station on the plant's offboard link, and the vehicle it found."""
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    system = sdk.first_autopilot(15.0)
    assert system is not None, "MAVSDK found no autopilot"
    return sdk, system


def wait_healthy(telemetry: Telemetry, timeout: float = 15.0):
    """The usual MAVSDK loop: wait until the global position (GPS) is good and the vehicle armable."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        health = telemetry.health()
        if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
            return health
        time.sleep(0.1)
    raise AssertionError(f"never healthy: {vars(telemetry.health())}")


def wait_mode(telemetry: Telemetry, name: str, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while telemetry.flight_mode().name != name:
        assert time.monotonic() < deadline, f"mode {telemetry.flight_mode().name}, not {name}"
        time.sleep(0.05)
    assert telemetry.armed()


def _state(pv) -> tuple[float, ...]:
    return (pv.position.north_m, pv.position.east_m, pv.position.down_m,
            pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s)


def fly_offboard(offboard: Offboard, states: queue.Queue, guidance: ClosedLoopGuidance, plant, timeout: float):
    """Answer the newest state with the guidance's command, as NED acceleration, until touchdown.

    The lockstep plant (``--lockstep-trigger setpoint``) steps once per setpoint, so the scenario
    time is the count of new states times the step (a state seen twice is the plant re-sending
    while it waits). MAVSDK also re-sends the last setpoint at 20 Hz by itself: each re-send is
    one more step, so only the newest state is answered (one setpoint per batch of states keeps
    a single step in flight)."""
    last, k = None, -1
    deadline = time.monotonic() + timeout
    while '"touchdown"' not in plant.stdout():
        assert time.monotonic() < deadline, "no touchdown in time"
        try:
            batch = [states.get(timeout=1.0)]
        except queue.Empty:
            continue
        while not states.empty():
            batch.append(states.get_nowait())
        fresh = False
        for pv in batch:
            if _state(pv) != last:
                last, k, fresh = _state(pv), k + 1, True
        if not fresh:
            continue
        t, r, v = k * DT, ned_to_enu(last[:3]), ned_to_enu(last[3:])
        guidance.observe(t, r, v)
        guidance.update(t, r, v)
        a_c = guidance.command(t, DT, r, v)
        guidance.issue(a_c)
        n, e, d = (float(x) for x in control_to_setpoint_ned(a_c))
        offboard.set_acceleration_ned(AccelerationNed(n, e, d))
    return json.loads(next(line for line in plant.stdout().splitlines() if '"touchdown"' in line))


@pytest.mark.slow
def test_mavsdk_lands_the_plant_in_offboard():
    with PlantProcess(["--lockstep", "--lockstep-trigger", "setpoint", "--exit-on-touchdown"]) as plant:
        sdk, system = connect(plant.offboard_port)
        try:
            assert system.autopilot_type() == mavsdk.Autopilot.PX4
            telemetry, action, offboard, param = Telemetry(system), Action(system), Offboard(system), Param(system)
            states: queue.Queue = queue.Queue()
            telemetry.subscribe_position_velocity_ned(lambda pv, _ud: states.put(pv))
            wait_healthy(telemetry)
            assert param.get_param_int("SCN_SEED") == 0  # an INT32, read as one
            assert param.get_param_int("HOME_LAT") == 284858330  # degE7, exact
            first = _state(states.get(timeout=5.0))  # the frozen initial state (the plant re-sends it)
            guidance = ClosedLoopGuidance(GuidanceSettings(), Environment())
            guidance.update(0.0, ned_to_enu(first[:3]), ned_to_enu(first[3:]))
            assert telemetry.flight_mode().name == "HOLD"  # PX4's Hold (AUTO.LOITER), named by MAVSDK
            action.arm()
            offboard.set_acceleration_ned(AccelerationNed(*control_to_setpoint_ned(guidance.command(0.0, DT))))
            time.sleep(0.3)  # MAVSDK re-sends it at 20 Hz: a stream (> 2 Hz), which offboard needs
            offboard.start()
            wait_mode(telemetry, "OFFBOARD")
            td = fly_offboard(offboard, states, guidance, plant, 200.0)
            # GPS_RAW_INT runs on sim time: in lockstep it flows once the client steps the vehicle.
            assert telemetry.gps_info().fix_type.name == "FIX_3D" and telemetry.gps_info().num_satellites == 12
        finally:
            sdk.destroy()
    print(json.dumps(td))
    assert td["eps_r"] < 0.1 and td["eps_v"] < 0.1, td
    assert np.isfinite(td["t"]) and 30.0 < td["t"] < 60.0
