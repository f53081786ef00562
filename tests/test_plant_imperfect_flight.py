"""Vehicle profiles through real plant processes: the MAVLink stream is the point.

Open-loop lockstep flights (the command depends only on the scenario step, so two
runs receive the same messages): the sensor delay shifts LOCAL_POSITION_NED by
exactly its steps, ``sp_ms`` names the setpoint that reached the engine, the bounds
are reported (one STATUSTEXT, ``thr_clip``, the count in the touchdown line), a
profile flight is reproducible bit for bit, and bad profiles are usage errors.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from support.plant import PlantClient, PlantProcess, fly_lockstep

from mavguide.cli.common import MAX_JSON_BYTES
from mavguide.cli.plant import main, parse_config
from plant_sim.profile import PRESETS

pytestmark = [pytest.mark.timeout(90), pytest.mark.integration]


def descent(j: int):
    return (0.5, -0.3, -10.0)  # NED a_sp: 19.8 m/s^2 up, a slowing descent from 9 km


def run(args: list[str], command=descent, max_frames: int | None = 120):
    plant = PlantProcess(["--lockstep", "--exit-on-touchdown", *args])
    client = PlantClient(plant.offboard_port)
    try:
        plant.start()
        try:
            flight = fly_lockstep(client, command, max_frames)
        except AssertionError as exc:
            raise AssertionError(f"{exc}\nplant stderr:\n{plant.stderr()[-3000:]}") from None
        if max_frames is None:
            plant.proc.wait(10.0)
        return flight, plant.stdout().splitlines()
    finally:
        plant.stop()
        client.close()
        plant._dir.cleanup()


def flown(flight):
    """The frames of the scenario by stamp (a re-sent frame is the same frame)."""
    return {f.ms: f for f in flight.frames if f.scen_t >= 0}


def test_sensor_delay_shifts_the_state_stream_by_exactly_its_steps():
    ideal = flown(run([])[0])
    late = flown(run(["--sensor-delay-ms", "60"])[0])  # 3 steps at 50 Hz
    stamps = sorted(ideal)
    assert stamps == sorted(late) and len(stamps) > 100
    start = np.array(ideal[stamps[0]].state)
    for j, ms in enumerate(stamps[:4]):  # before the start: along v0, 60 ms late like the rest
        back = np.concatenate([start[:3] + start[3:] * (j - 3) * 0.02, start[3:]])
        assert np.allclose(late[ms].state, back, rtol=0, atol=2e-3)  # float32 at 9 km: 1 mm
    assert all(late[ms].state == ideal[ms - 60].state for ms in stamps[3:])
    assert late[stamps[-1]].state != ideal[stamps[-1]].state


@pytest.mark.parametrize("delay_ms, lag_ms", [(0, 20), (40, 60), (30, 40)])
def test_sp_ms_names_the_setpoint_that_reached_the_engine(delay_ms, lag_ms):
    flight = flown(run(["--thrust-delay-ms", str(delay_ms)])[0])
    stamps = sorted(flight)[1:]  # from the first frame after a flown step
    first = sorted(flight)[0]
    # The engine holds the first setpoint until a later one reaches it; then the newest that
    # reached it over the step is the one answering the frame lag_ms before.
    assert all(flight[ms].sp_ms == max(first, ms - lag_ms) for ms in stamps)


def test_bounds_are_reported_once_counted_and_flagged():
    big, small = (0.0, 4.0, -25.0), (0.0, 0.0, 7.0)  # 34.8 m/s^2 tilted 6.6 deg; 2.8 m/s^2 up

    def command(j):
        return big if 0 <= j % 20 < 5 else small

    args = ["--r0", "0", "0", "300", "--v0", "0", "0", "-30", "--thrust-max", "15", "--tilt-max-deg", "5"]
    flight, out = run(args, command, max_frames=None)
    event = json.loads(out[-1])
    assert event["event"] == "touchdown"
    last_step = int(event["t"] * 50.0)  # the step that touched down was flown too
    assert event["saturated_steps"] == sum(command(j) == big for j in range(last_step + 1)) > 0
    texts = [m.text for m in flight.messages if m.get_type() == "STATUSTEXT"]
    assert texts.count("Thrust bound reached: command clipped") == 1
    clip = {m.time_boot_ms: m.value for m in flight.messages
            if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "thr_clip"}
    assert set(clip.values()) == {0.0, 1.0}


def test_a_harsh_flight_is_reproducible_bit_for_bit_and_its_seed_matters():
    args = ["--profile", "harsh", "--wind", "any", "--seed", "5"]
    a, b = flown(run(args)[0]), flown(run(args)[0])
    assert a == b and len(a) > 100
    c = flown(run([*args, "--vehicle-seed", "6"])[0])
    assert sorted(a) == sorted(c) and a != c


def test_the_ideal_profile_named_flies_like_no_profile():
    assert flown(run(["--profile", "ideal"])[0]) == flown(run([])[0])


# ----------------------------------------------------------------------------- usage errors
def test_a_profile_file_and_flags_make_the_configuration(tmp_path):
    path = tmp_path / "veh.json"
    path.write_text(json.dumps({"sigma_r": 0.2, "thrust_max": 30.0}))
    cfg, _ = parse_config(["--profile", str(path), "--thrust-lag-ms", "40"])
    assert (cfg.profile.sigma_r, cfg.profile.thrust_max, cfg.profile.thrust_lag_ms) == (0.2, 30.0, 40.0)
    cfg, _ = parse_config(["--profile", "harsh", "--sigma-r", "0"])
    assert cfg.profile == PRESETS["harsh"].replace(sigma_r=0.0)
    assert parse_config([])[0].profile == PRESETS["ideal"]


BAD_FILES = {
    "negative sigma": ('{"sigma_r": -1}', "sigma_r must be in [0, 1000], got -1"),
    "min above max": ('{"thrust_min": 20, "thrust_max": 10}', "thrust_min 20 is above thrust_max 10"),
    "unknown key": ('{"sigma_r": 0.1, "noise": 2}', "unknown profile field(s): noise"),
    "not an object": ("[1, 2]", "a JSON object"),
    "not JSON": ("{sigma_r: 1}", "is not JSON"),
    "a string value": ('{"thrust_scale": "1.02"}', "must be a number"),
    "NaN": ('{"sigma_v": NaN}', "must be finite"),
    "too deep": ("[" * 100 + "]" * 100, "nests deeper than 32"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_profile_files_are_one_line_usage_errors(tmp_path, capsys, name):
    content, why = BAD_FILES[name]
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert main(["--profile", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mavguide plant-sim: error: --profile") and why in err


def test_a_huge_profile_file_is_a_usage_error(tmp_path, capsys):
    path = tmp_path / "huge.json"
    path.write_text('{"sigma_r": 0.1, "pad": "' + "x" * MAX_JSON_BYTES + '"}')
    assert main(["--profile", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "larger than 16 MiB" in err


@pytest.mark.parametrize("argv", [
    ["--profile", "superb"], ["--sigma-r", "-0.1"], ["--thrust-min", "20", "--thrust-max", "10"],
    ["--thrust-scale", "0"], ["--thrust-lag-ms", "0.5"], ["--tilt-max-deg", "181"], ["--mass-factor", "nan"],
    ["--vehicle-seed", "-1"],
], ids=lambda a: " ".join(a))
def test_bad_profile_flags_are_one_line_usage_errors(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mavguide plant-sim: error:") and "Traceback" not in err


def test_an_answer_to_the_frame_before_arming_never_flies_the_first_step():
    """Regression: in lockstep the scenario started at the frame waiting when ARM came, so an
    answer to it sent before the ARM (a pre-flight command) flew the first step if it arrived
    after the ARM, and a fresh answer if it arrived before: timing decided the flight. Now
    the arming sends a new frame stamped t = 0, and only its answer starts the flight."""
    from pymavlink import mavutil

    mavlink = mavutil.mavlink
    plant = PlantProcess(["--lockstep", "--r0", "0", "0", "500", "--v0", "0", "0", "-20"])
    client = PlantClient(plant.offboard_port)
    try:
        plant.start()
        lpn = client.recv("LOCAL_POSITION_NED", 10.0)
        for _ in range(3):
            client.setpoint(lpn.time_boot_ms, (0.0, 0.0, 0.0))
            lpn = client.recv("LOCAL_POSITION_NED", 2.0, lambda m, ms=lpn.time_boot_ms: m.time_boot_ms != ms)
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6).result == mavlink.MAV_RESULT_ACCEPTED
        waiting = client.recv("LOCAL_POSITION_NED", 2.0).time_boot_ms  # the frame waiting now
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        client.setpoint(waiting, (0.0, 0.0, -30.0))  # the late answer to the pre-arm frame
        start = client.recv("LOCAL_POSITION_NED", 2.0, lambda m: m.time_boot_ms > waiting)
        assert start is not None and start.time_boot_ms == waiting + 20  # one frozen step on
        assert (start.z, start.vz) == (lpn.z, lpn.vz)  # still frozen at the initial state
        client.setpoint(start.time_boot_ms, (0.0, 0.0, 0.0))  # a_sp 0: the thrust holds gravity
        flown = client.recv("LOCAL_POSITION_NED", 2.0, lambda m: m.time_boot_ms > start.time_boot_ms)
        # hover (the drag aside) at 20 m/s down; the late -30 m/s^2 would have braked it by 0.6 m/s
        assert abs(flown.vz - start.vz) < 0.05, (start.vz, flown.vz)
    finally:
        plant.stop()
        client.close()
        plant._dir.cleanup()
