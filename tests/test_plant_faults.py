"""Failure injection in the plant: MAV_CMD_INJECT_FAILURE with PX4's answers (pymavlink, every
ACK and NACK), what each fault does to a lockstep flight, and the fault schedule's checks."""
from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
import time

import pytest
from support.plant import PlantClient, PlantProcess, fly_lockstep

from mavguide.launcher import child_env
from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
from plant_sim.faults import SUPPORTED, TYPES, UNITS, FaultError, parse_schedule

pytestmark = pytest.mark.timeout(300)

INJECT = mavlink.MAV_CMD_INJECT_FAILURE
ACCEPTED, DENIED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
GPS, BARO = mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_UNIT_SENSOR_BARO
MOTOR, LINK = mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
OK, OFF, WRONG = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_WRONG
G = 9.80665
HOVER = (0.0, 0.0, 0.0)  # NED acceleration setpoint: the net acceleration (the plant adds the weight)


def set_int_param(client: PlantClient, name: str, value: int) -> int:
    """PARAM_SET of an INT32 in PX4's bytewise encoding; the value the vehicle answers."""
    wire = struct.unpack("<f", struct.pack("<i", value))[0]
    client.mav.param_set_send(1, 1, name.encode(), wire, mavlink.MAV_PARAM_TYPE_INT32)
    msg = client.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
    assert msg is not None, f"no PARAM_VALUE for {name}"
    return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]


def state_after(client: PlantClient, frames: int = 5):
    """A LOCAL_POSITION_NED a few frames after now (real time)."""
    msg = None
    for _ in range(frames):
        msg = client.recv("LOCAL_POSITION_NED", 2.0)
    assert msg is not None
    return msg


def finite(msg) -> list[bool]:
    return [math.isfinite(getattr(msg, f)) for f in ("x", "y", "z", "vx", "vy", "vz")]


def test_inject_failure_answers_as_px4():
    """DENIED while SYS_FAILURE_EN is 0 (nothing changes), then ACCEPTED for every simulated unit and
    type, UNSUPPORTED for every other one, DENIED for bad parameters; ``ok`` clears."""
    with PlantProcess(["--speedup", "1"]) as plant:
        gcs = PlantClient(plant.gcs_port)
        try:
            assert gcs.recv("HEARTBEAT", 90.0) is not None  # a loaded machine starts it slowly
            assert gcs.command(INJECT, GPS, OFF, 0).result == DENIED
            assert all(finite(state_after(gcs))), "a refused injection changed the state"
            assert set_int_param(gcs, "SYS_FAILURE_EN", 1) == 1
            for unit, unit_name in UNITS.items():
                for kind, kind_name in TYPES.items():
                    if kind_name == "ok":
                        continue
                    want = ACCEPTED if kind_name in SUPPORTED.get(unit_name, ()) else UNSUPPORTED
                    ack = gcs.command(INJECT, unit, kind, 0)
                    assert ack is not None and ack.result == want, (unit_name, kind_name, ack)
                    if want == ACCEPTED:
                        assert gcs.command(INJECT, unit, OK, 0).result == ACCEPTED
            assert gcs.command(INJECT, mavlink.FAILURE_UNIT_SENSOR_GYRO, OK, 0).result == UNSUPPORTED
            assert gcs.command(INJECT, 77, OFF, 0).result == UNSUPPORTED  # no such unit
            assert gcs.command(INJECT, GPS, 42, 0).result == UNSUPPORTED  # no such type
            bad = [(math.nan, OFF, 0), (GPS, math.nan, 0), (GPS, OFF, math.nan), (GPS, OFF, 2), (GPS, 1.5, 0),
                   (MOTOR, WRONG, 0, 5.0), (MOTOR, WRONG, 0, math.inf), (MOTOR, WRONG, 0, 0.5, -1.0),
                   (MOTOR, WRONG, 0, 0.5, math.inf), (GPS, OFF, 0, 3.0),
                   (LINK, OFF, 0, 0.0, 1e9)]
            for params in bad:
                ack = gcs.command(INJECT, *params)
                assert ack is not None and ack.result == DENIED, (params, ack)
            assert all(finite(state_after(gcs))), "a refused injection changed the state"
            assert gcs.command(INJECT, GPS, OFF, 0).result == ACCEPTED
            assert finite(state_after(gcs)) == [False, False, True, False, False, False]  # NED x, y and v
            assert gcs.command(INJECT, BARO, OFF, 1).result == ACCEPTED
            assert not any(finite(state_after(gcs)))
            assert gcs.command(INJECT, GPS, OK, 0).result == ACCEPTED
            assert finite(state_after(gcs)) == [True, True, False, True, True, True]
            assert gcs.command(INJECT, BARO, OK, 0).result == ACCEPTED
            assert all(finite(state_after(gcs)))
            log = plant.stderr()
        finally:
            gcs.close()
    assert "Fault start: gps off" in log and "Fault end: baro off" in log


def _fly(args, frames: int, command=lambda j: HOVER):
    with PlantProcess(["--lockstep", "--r0", "0", "0", "1500", "--v0", "0", "0", "0", *args]) as plant:
        client = PlantClient(plant.offboard_port)
        try:
            assert client.recv("HEARTBEAT", 90.0) is not None  # a loaded machine starts it slowly
            flight = fly_lockstep(client, command, max_frames=frames)
            log = plant.stderr()
        finally:
            client.close()
    return flight, log


def write_schedule(tmp_path, faults) -> str:
    path = tmp_path / "faults.json"
    path.write_text(json.dumps(faults))
    return str(path)


@pytest.mark.integration
def test_scheduled_faults_act_on_the_flight(tmp_path):
    """Engine off from t = 0.2 s for 0.2 s: free fall (v_z grows by g dt a frame), then hover again; GPS
    stuck from t = 0.6 s; baro wrong by +50 m from 2 s below 1500 m; each start and end said."""
    schedule = write_schedule(tmp_path, [
        {"unit": "motor", "type": "off", "at_t": 0.2, "duration": 0.2},
        {"unit": "gps", "type": "stuck", "at_t": 0.6},
        {"unit": "baro", "type": "wrong", "at_altitude": 1499.0, "parameter": 50.0},
    ])
    flight, log = _fly(["--faults", schedule], 60)
    flown = [f for f in flight.frames if f.scen_t >= 0]
    vz = [f.state[5] for f in flown]  # NED: down positive
    dt = 0.02
    hover_dv = vz[5] - vz[4]  # frames of t 0.08 -> 0.1: engine on
    assert abs(hover_dv) < 1e-3
    falling = [vz[k + 1] - vz[k] for k in range(11, 19)]  # t 0.22 .. 0.38: engine off
    assert all(abs(dv - G * dt) < 0.01 for dv in falling), falling
    assert abs(vz[25] - vz[24]) < 1e-3  # engine back
    stuck = {f.state[:2] + f.state[3:5] for f in flown if 0.62 <= f.scen_t <= 1.2}
    assert len(stuck) == 1  # horizontal position and velocity frozen
    z = [(f.scen_t, -f.state[2]) for f in flown]
    assert "Fault start: motor off 0.2s" in log and "Fault end: motor off 0.2s" in log
    assert "Fault start: gps stuck" in log
    jump = [alt for t, alt in z if t > 0.0]
    assert max(jump) - min(jump) < 60.0


@pytest.mark.integration
def test_offboard_link_lost_in_lockstep(tmp_path):
    """mavlink_signal off for 0.5 s at t = 0.2: the vehicle flies 25 frames on its own (its last
    setpoint held), and the client's next frame is 0.5 s later."""
    schedule = write_schedule(tmp_path, [{"unit": "mavlink_signal", "type": "off", "at_t": 0.2, "duration": 0.5}])
    flight, log = _fly(["--faults", schedule], 30)
    times = [round(f.scen_t, 3) for f in flight.frames if f.scen_t >= 0]
    gaps = [round(b - a, 3) for a, b in zip(times[:-1], times[1:], strict=True)]
    assert max(gaps) == pytest.approx(0.5, abs=0.021), gaps
    assert "Fault end: mavlink_signal off 0.5s" in log


@pytest.mark.integration
def test_the_failsafe_entered_while_the_link_was_down_is_announced_with_the_next_frame(tmp_path):
    """mavlink_signal off for 1.5 s at t = 0.2: the setpoint-loss failsafe (COM_OF_LOSS_T, 1 s) takes
    the vehicle out of offboard while nothing gets through. The heartbeat saying so comes with the
    first frame after the link's return (a heartbeat a second of wall time later is tens of lockstep
    frames late: a client would fly them believing its setpoints are flown)."""
    schedule = write_schedule(tmp_path, [{"unit": "mavlink_signal", "type": "off", "at_t": 0.2, "duration": 1.5}])
    flight, _ = _fly(["--faults", schedule], 12)  # 10 frames before the loss, 2 after it
    modes = [m.custom_mode for m in flight.messages if m.get_type() == "HEARTBEAT"]
    assert modes and not px4_modes.is_offboard(modes[-1]), modes


BAD_SCHEDULES = [
    ({"unit": "gps"}, "JSON list"),
    ([{"unit": "gyro", "type": "off", "at_t": 1}], "not simulated"),
    ([{"unit": "gps", "type": "garbage", "at_t": 1}], "not simulated"),
    ([{"unit": "gps", "type": "off"}], "exactly one onset"),
    ([{"unit": "gps", "type": "off", "at_t": 1, "at_altitude": 5}], "exactly one onset"),
    ([{"unit": "gps", "type": "off", "at_t": 1, "when": 2}], "unknown key"),
    ([{"unit": "motor", "type": "wrong", "at_t": 1, "parameter": 3.0}], "out of"),
    ([{"unit": "motor", "type": "off", "at_t": 1, "duration": -1}], "duration"),
    ([{"unit": "motor", "type": "ok", "at_t": 1}], "clears"),
    ([{"unit": "gps", "type": "off", "at_t": "soon"}], "finite number"),
    ([{"unit": "gps", "type": "off", "at_t": -1}], "out of"),
]


@pytest.mark.parametrize(("data", "why"), BAD_SCHEDULES)
def test_bad_schedules_are_refused(data, why):
    with pytest.raises(FaultError, match=why):
        parse_schedule(data)


@pytest.mark.parametrize("text", ['[{"unit": "gps", "type": "off", "at_t": NaN}]', "[{", "[1]"])
def test_bad_fault_file_exits_2(tmp_path, text):
    path = tmp_path / "faults.json"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "mavguide", "plant-sim", "--faults", str(path)],
                          capture_output=True, text=True, timeout=60, env=child_env())
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavguide plant-sim: error: --faults"), proc.stderr


def inject_when_enabled(failure, unit, kind, timeout: float = 10.0) -> None:
    """MAVSDK's failure plugin learns SYS_FAILURE_EN from the PARAM_VALUE broadcast: until it has,
    it refuses by itself (DISABLED) without sending anything."""
    from mavsdk.plugins.failure import FailureError, FailureResult

    deadline = time.monotonic() + timeout
    while True:
        try:
            failure.inject(unit, kind, 0)
            return
        except FailureError as exc:
            if exc.result != FailureResult.DISABLED or time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@pytest.mark.integration
def test_mavsdk_failure_plugin_injects():
    """MAVSDK's failure plugin, as on PX4: refused while SYS_FAILURE_EN is 0 (MAVSDK reads the INT32
    itself, or the vehicle denies), then GPS off and the motor scaled are accepted and act, gyro off is unsupported."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.failure import Failure, FailureError, FailureResult, FailureType, FailureUnit
    from mavsdk.plugins.param import Param

    with PlantProcess(["--speedup", "1"]) as plant:
        gcs = PlantClient(plant.gcs_port)
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{plant.offboard_port}") == mavsdk.ConnectionResult.SUCCESS
            system = sdk.first_autopilot(90.0)
            assert system is not None, "MAVSDK found no autopilot"
            failure, param = Failure(system), Param(system)
            with pytest.raises(FailureError) as refused:
                failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            # DISABLED if MAVSDK has read SYS_FAILURE_EN by then, else the vehicle's DENIED.
            assert refused.value.result in (FailureResult.DISABLED, FailureResult.DENIED)
            assert all(finite(state_after(gcs)))
            param.set_param_int("SYS_FAILURE_EN", 1)
            assert param.get_param_int("SYS_FAILURE_EN") == 1
            failure = Failure(system)  # a new plugin reads the parameter again
            inject_when_enabled(failure, FailureUnit.SENSOR_GPS, FailureType.OFF)
            assert finite(state_after(gcs)) == [False, False, True, False, False, False]
            failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.WRONG, 0)  # param4 NaN: the default 0.7
            with pytest.raises(FailureError) as unsupported:
                failure.inject(FailureUnit.SENSOR_GYRO, FailureType.OFF, 0)
            assert unsupported.value.result == FailureResult.UNSUPPORTED
            failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
            assert all(finite(state_after(gcs)))
            log = plant.stderr()
        finally:
            sdk.destroy()
            gcs.close()
    assert "Fault start: motor wrong 0.7" in log and "Fault end: gps off" in log
