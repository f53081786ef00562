"""The node against a standard MAVLink vehicle: TIMESYNC, bad input from the autopilot, and a real
PX4 SITL (SIH) landed through standard MAVLink alone (skipped without PX4_SIH_DIR)."""
from __future__ import annotations

import json
import math
import subprocess

import pytest
from conftest import MAVGUIDE, child_env

from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
from mavguide.node.timesync import MAX_RTT, TimeSync
from mavguide.node.view import Repeat, State, Status, VehicleView
from plant_sim import px4_sih

S = 1_000_000_000  # ns


def _synced(rate: float = 1.0, offset: float = 100.0, rtt: float = 0.01, n: int = 10) -> TimeSync:
    ts = TimeSync()
    for k in range(n):
        sent = int((1.0 + 0.1 * k) * S)
        _, ts1 = ts.request(sent)
        mid = (sent + rtt * S / 2) / S
        assert ts.reply(int((offset + rate * mid) * S), ts1, int(sent + rtt * S))
    return ts


def test_timesync_measures_the_round_trip_and_a_clock_running_five_times_faster():
    ts = _synced(rate=5.0, rtt=0.02)
    assert ts.rtt == pytest.approx(0.02)
    assert ts.rate == pytest.approx(5.0)
    assert ts.vehicle_time(3.0) == pytest.approx(100.0 + 5.0 * 3.0)
    # a state stamped at the vehicle's now: a command sent now arrives half a round trip later
    assert ts.lead(115.0, 3.0) == pytest.approx(5.0 * 0.01)


def test_timesync_refuses_replies_from_the_future_unasked_slow_or_jumped_and_counts_them():
    ts = _synced()
    _, ts1 = ts.request(3 * S)
    assert not ts.reply(200 * S, ts1, 2 * S)  # received before it was sent: from the future
    assert not ts.reply(200 * S, 12345, 3 * S)  # answers no request of ours
    _, ts1 = ts.request(4 * S)
    assert not ts.reply(200 * S, ts1, int((4 + MAX_RTT + 1) * S))  # slower than MAX_RTT
    _, ts1 = ts.request(5 * S)
    assert not ts.reply(10_000 * S, ts1, 5 * S + 1000)  # the clock jumped by hours
    assert ts.rejected == 4
    assert ts.vehicle_time(5.0) == pytest.approx(105.0)


def test_timesync_takes_a_clock_that_stays_jumped():
    ts = _synced()
    for k in range(10):
        sent = (20 + k) * S
        _, ts1 = ts.request(sent)
        ts.reply(int((5000.0 + 20 + k) * S), ts1, sent)
    assert ts.vehicle_time(29.0) == pytest.approx(5029.0, abs=0.01)


def _lpn(ms: int, z: float = -10.0, x: float = 0.0):
    return mavlink.MAVLink_local_position_ned_message(ms, x, 0.0, z, 0.0, 0.0, 0.0)


def test_a_nan_state_and_a_clock_jump_are_refused_and_counted():
    view = VehicleView()
    assert isinstance(view.absorb(_lpn(1000), 0), State)
    assert view.absorb(_lpn(1020, x=math.nan), 1) is None
    assert view.absorb(_lpn(4_000_000), 2) is None  # 66 minutes later, once
    assert isinstance(view.absorb(_lpn(1040), 3), State)
    assert view.rejected == 2 and view.clock_jumps == 1 and view.time_boot_ms == 1040
    for k in range(3):  # the clock really moved on: believed on the third
        view.absorb(_lpn(9_000_000 + k), 4 + k)
    assert view.time_boot_ms == 9_000_002


def test_the_view_returns_each_change_as_a_value():
    view = VehicleView()
    state = view.absorb(_lpn(1000, z=-10.0, x=3.0), 0)
    assert isinstance(state, State) and state.time_boot_ms == 1000
    assert state.r_enu.tolist() == [0.0, 3.0, 10.0] and state.v_enu.tolist() == [0.0, 0.0, 0.0]  # NED -> ENU
    repeat = view.absorb(_lpn(1000, z=-99.0), 1)  # the same frame again: the state first measured
    assert isinstance(repeat, Repeat) and repeat.state.time_boot_ms == 1000 and repeat.state.r_enu[2] == 10.0
    assert view.absorb(_lpn(980), 2) is None  # an older frame
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    beat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ROCKET, mavlink.MAV_AUTOPILOT_PX4,
                                             mavlink.MAV_MODE_FLAG_SAFETY_ARMED, px4_modes.OFFBOARD,
                                             mavlink.MAV_STATE_EMERGENCY, 3)
    beat.pack(mav)
    status = view.absorb(beat, 3)
    assert status == Status(armed=True, custom_mode=px4_modes.OFFBOARD, system_status=mavlink.MAV_STATE_EMERGENCY)
    assert status.failsafe and view.absorb(beat, 3) is None  # the same fact again: nothing new
    assert view.absorb(mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND), 4) is None


def test_a_flickering_landed_state_is_not_a_touchdown():
    view = VehicleView(landed_confirmations=2)
    on, air = mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR
    for state in (on, air, on, air):
        view.absorb(mavlink.MAVLink_extended_sys_state_message(0, state), 0)
        assert not view.on_ground
    assert view.landed_flickers == 2
    view.absorb(mavlink.MAVLink_extended_sys_state_message(0, on), 0)
    view.absorb(mavlink.MAVLink_extended_sys_state_message(0, on), 0)
    assert view.on_ground


@pytest.mark.slow
@pytest.mark.integration
def test_the_node_lands_a_real_px4_sih_by_standard_mavlink():
    """px4 (SIH quadrotor) at speed 5: climb to 30 m, 15 m and 20 m off the pad, land on it; PX4's
    land detector and auto-disarm end the flight; the ground truth judges the touchdown."""
    reason = px4_sih.skip_reason()
    if reason:
        pytest.skip(reason)
    instance = px4_sih.free_instance(avoid=(6, 7))
    truth = px4_sih.GroundTruth(19410 + instance)
    try:
        with px4_sih.Px4Sih(instance, speed=5.0) as px4:
            node = subprocess.run(
                [*MAVGUIDE, "node", "--mavlink", f"udpin:127.0.0.1:{14540 + instance}", "--profile", "sih_quad",
                 "--start", "15", "-20", "30", "--json", "--no-telemetry"],
                capture_output=True, text=True, env=child_env(), timeout=240)
            px4_log = px4.log_text()
    finally:
        truth.close()
    # a failure shows the three witnesses: the node, SIH's ground truth and PX4's own log
    warnings = [line for line in px4_log.splitlines() if "WARN" in line or "ERROR" in line]
    evidence = f"{node.stderr[-3000:]}\nground truth touchdowns: {truth.touchdowns()}\npx4 warnings: {warnings[-20:]}"
    assert node.returncode == 0, evidence
    summary = json.loads(node.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "landed" and summary["vehicle_disarmed"] and not summary["failsafe"], evidence
    assert "ON_GROUND" in summary["eps_source"] and summary["vehicle_type"] == "px4"
    # PX4 keeps 2-5x of its speed factor 5 on a shared machine (docs/px4.md): the TIMESYNC fit reads the
    # rate its own states' stamps show over the same seconds
    assert summary["timesync_replies"] > 0 and summary["timesync_clock_rate"] > 1.0
    assert summary["timesync_clock_rate"] == pytest.approx(summary["state_clock_rate"], rel=0.2)
    touchdowns = truth.touchdowns()
    assert len(touchdowns) == 1, touchdowns
    # PX4's horizontal estimate errs by up to about 1 m in these flights (docs/px4.md): on the pad, at
    # most MPC_LAND_SPEED down
    assert touchdowns[0]["distance"] <= 1.5 and touchdowns[0]["vertical_speed"] <= 0.7, touchdowns


def _node_with(flown):
    import numpy as np

    from mavguide.launcher import free_udp_port
    from mavguide.node.config import NodeConfig
    from mavguide.node.link import open_link
    from mavguide.node.node import GuidanceNode

    config = NodeConfig(mavlink=f"udpin:127.0.0.1:{free_udp_port()}")
    node = GuidanceNode(config, open_link(config), log=lambda _t: None)
    for t, z, vz, in_plan in flown:
        node.flown.append((t, np.array([0.1, 0.0, z]), np.array([0.0, 0.0, vz]), in_plan))
    return node


def _flight(arrival_vz: float, steady: bool):
    """The plan's last second arriving at ``arrival_vz``, PX4 braking it (a stop in the air), then
    the descent (2 s at 0.5 m/s if ``steady``) and the ground."""
    flown = [(0.02 * k, 3.0 - 0.02 * k, arrival_vz, True) for k in range(50)]
    t = 1.0
    for vz in (-1.0, -0.3, 0.05, -0.2):  # braking: a moment stopped, in the air
        flown.append((t, 2.0, vz, False))
        t += 0.1
    for _ in range(100 if steady else 0):
        flown.append((t, 1.5, -0.5, False))
        t += 0.02
    for _ in range(50):
        flown.append((t, 0.4, 0.0, False))
        t += 0.02
    return flown


def test_the_touchdown_witness_is_the_held_descent_not_the_braking_of_the_plans_arrival():
    from mavguide.node import standard

    node = _node_with(_flight(arrival_vz=-2.7, steady=True))
    try:
        _, _, v = standard.touchdown_state(node)
        assert -v[2] == pytest.approx(0.5)
    finally:
        node.close()


def test_a_descent_that_never_descended_met_the_ground_before_it_at_the_plans_speed():
    from mavguide.node import standard

    node = _node_with(_flight(arrival_vz=-4.0, steady=False))
    try:
        _, _, v = standard.touchdown_state(node)
        assert -v[2] == pytest.approx(4.0)
    finally:
        node.close()


def test_a_timesync_request_sent_with_a_command_measures_its_lead_directly():
    ts = TimeSync()
    _, ts1 = ts.request(1 * S, stamp=40.0)  # a lockstep vehicle waits at the state: its clock reads it
    assert ts.reply(40 * S, ts1, int(1.001 * S)) and ts.leads[-1] == 0.0
    _, ts1 = ts.request(2 * S, stamp=40.0)  # in real time the command arrived 0.2 s of vehicle time later
    assert ts.reply(int(40.2 * S), ts1, int(2.04 * S)) and ts.leads[-1] == pytest.approx(0.2)
    _, ts1 = ts.request(3 * S, stamp=40.0)
    assert not ts.reply(int(140.0 * S), ts1, int(3.01 * S))  # a clock 100 s on: no lead is that long
    _, ts1 = ts.request(4 * S, stamp=40.0)
    assert not ts.reply(int(30.0 * S), ts1, int(4.01 * S))  # arrived 10 s before the state was sent
    assert ts.rejected == 2 and list(ts.leads) == [0.0, pytest.approx(0.2)]


def test_a_rockets_witness_is_its_last_moving_state_not_the_stop_a_late_report_trails():
    """The states after the contact stand still on the ground; an ON_GROUND report that arrives
    behind them must not turn a touchdown at 30 m/s into a stop."""
    from mavguide.node import standard

    flown = [(0.02 * k, 30.0 - 0.6 * k, -30.0, True) for k in range(50)]  # down at 30 m/s to the ground
    flown += [(1.0 + 0.02 * k, 0.0, 0.0, True) for k in range(10)]  # stopped on it
    node = _node_with(flown)
    try:
        t, r, v = standard.contact_state(node)
        assert t == pytest.approx(0.98) and v[2] == -30.0
    finally:
        node.close()


def test_the_descent_holds_its_height_until_over_the_pad():
    """A plan that arrives at the terminal height off the pad or still moving sideways: the
    descent holds the height (vz 0) while PX4 flies to the pad, then goes down at the landing
    speed; it does not come back up once down (PX4's estimate wanders near the ground)."""
    import numpy as np

    from mavguide.launcher import free_udp_port
    from mavguide.node import descent
    from mavguide.node.px4_rules import HOLD_MAX, TYPE_MASK_HOLD

    node = _node_with([])
    try:
        node.link.pinned = (1, 1, ("127.0.0.1", free_udp_port()))
        node.velocity_descent, node.descent_hold_ms = True, 1000

        def descend(ms, r, v):
            descent.descend(node, State(ms, np.array(r, dtype=float), np.array(v, dtype=float)))
            return node._last_setpoint.vz

        assert descend(1020, [0.6, 0.0, 2.0], [0.0, 0.0, 0.0]) == 0.0  # 0.6 m off
        held = node._last_setpoint  # held on the plans' end height, not on a vertical speed of 0
        assert held.type_mask == TYPE_MASK_HOLD and held.z == pytest.approx(-node.guidance.rf[2])
        assert descend(1040, [0.05, 0.0, 2.0], [0.05, 0.0, 0.0]) == 0.0  # over it, held less than a second
        assert descend(2000, [0.05, 0.0, 2.0], [0.4, 0.0, 0.0]) == 0.0  # over it, still moving
        assert descend(2020, [0.05, 0.0, 2.0], [0.05, 0.0, 0.0]) == pytest.approx(0.5)
        assert descend(2040, [0.6, 0.0, 1.0], [0.0, 0.0, -0.5]) == pytest.approx(0.5)  # down from here on
        node.descent_hold_ms = 1000  # never over it: down after HOLD_MAX all the same
        assert descend(1000 + int(HOLD_MAX * 1000) - 20, [0.6, 0.0, 2.0], [0.0, 0.0, 0.0]) == 0.0
        assert descend(1000 + int(HOLD_MAX * 1000), [0.6, 0.0, 2.0], [0.0, 0.0, 0.0]) == pytest.approx(0.5)
    finally:
        node.close()


def _range(ms: int, cm: int, orientation: int = mavlink.MAV_SENSOR_ROTATION_PITCH_270, quality: int = 0,
           max_cm: int = 10000):
    return mavlink.MAVLink_distance_sensor_message(ms, 0, max_cm, cm, 0, 0, orientation, 0, signal_quality=quality)


def test_the_view_keeps_a_downward_distance_sensors_valid_readings_only():
    view = VehicleView()
    view.absorb(_range(1000, 150), 0)  # before any state: no height of the estimate beside it
    assert len(view.ground_ranges) == 1 and view.ground_ranges[-1][:2] == (1000, 1.5)
    assert math.isnan(view.ground_ranges[-1][2])
    view.absorb(_lpn(1050, z=-1.8), 1)
    view.absorb(_range(1100, 90, orientation=mavlink.MAV_SENSOR_ROTATION_NONE), 2)  # facing forward
    view.absorb(_range(1100, 90, quality=1), 3)  # flagged invalid
    view.absorb(_range(1100, 900, max_cm=400), 4)  # beyond its own range
    view.absorb(_range(900, 90), 5)  # older than the one kept
    assert len(view.ground_ranges) == 1
    view.absorb(_range(1100, 90), 6)
    assert view.ground_ranges[-1] == (1100, 0.9, 1.8)


def test_the_speed_error_is_the_fitted_descent_by_the_sensor_less_the_estimates():
    """Against numpy's own line fit, on noisy readings; too few or stale readings, none."""
    import numpy as np

    from mavguide.node import descent

    rng = np.random.default_rng(3)
    ms = np.arange(0, 700, 100)
    truth = 1.2 - 0.45 * ms / 1e3 + rng.normal(0, 0.005, ms.size)  # down at 0.45 m/s by the sensor
    believed = 1.9 - 0.30 * ms / 1e3 + rng.normal(0, 0.01, ms.size)  # at 0.3 by the estimate, 0.7 m high
    readings = list(zip(ms.tolist(), truth.tolist(), believed.tolist(), strict=True))
    window = ms >= ms[-1] - descent.RANGE_WINDOW_MS
    expected = np.polyfit(ms[window] / 1e3, believed[window], 1)[0] - np.polyfit(ms[window] / 1e3, truth[window], 1)[0]
    assert descent.speed_error(readings, 600) == pytest.approx(expected, abs=1e-12)
    assert descent.speed_error(readings, 600) == pytest.approx(0.15, abs=0.03)
    assert descent.speed_error(readings[:3], 300) == 0.0  # three readings
    assert descent.speed_error(readings, 600 + descent.RANGE_FRESH_MS + 1) == 0.0  # the newest is stale
    jumped = [(t, h, b - 2.0 * t / 1e3) for t, h, b in readings]  # the estimate jumps 2 m in a second
    assert descent.speed_error(jumped, 600) == -descent.MAX_SPEED_ERROR  # bounded


def test_the_descent_asks_the_speed_that_makes_the_sensors_descent_the_one_meant():
    """A vehicle that tracks the speed asked on an estimate whose descent is 0.2 m/s slower than the
    distance sensor's (PX4 near the ground): within a window of readings the sensor's descent is
    the crawl speed, not 0.2 m/s faster."""
    import numpy as np

    from mavguide.launcher import free_udp_port
    from mavguide.node import descent

    node = _node_with([])
    try:
        node.link.pinned = (1, 1, ("127.0.0.1", free_udp_port()))
        node.velocity_descent, node.descent_hold_ms, node.crawl_since_ms = True, None, 0
        truth, believed, asked, down = 0.9, 1.6, [], []
        for ms in range(0, 3000, 20):
            descent.descend(node, State(ms, np.array([0.0, 0.0, believed]), np.array([0.0, 0.0, -0.3])))
            asked.append(node._last_setpoint.vz)
            believed -= 0.02 * asked[-1]
            truth -= 0.02 * (asked[-1] + 0.2)
            down.append(asked[-1] + 0.2)
            if ms % 100 == 0:
                node.view.ground_ranges.append((ms, truth, believed))
        assert asked[0] == pytest.approx(descent.CRAWL_SPEED)  # no readings yet
        assert np.mean(down[-50:]) == pytest.approx(descent.CRAWL_SPEED, abs=0.01)
    finally:
        node.close()


def test_the_last_metre_crawls_on_the_distance_sensors_height_else_the_estimates():
    """PX4 met the ground up to 0.25 m/s faster than the landing speed asked (SIH's ground truth,
    speed factor 5): the last metre goes at PX4's crawl speed, from the height a downward distance
    sensor reads (PX4's height estimate sat up to a metre high), else from the estimate; once begun,
    the crawl holds."""
    import numpy as np

    from mavguide.launcher import free_udp_port
    from mavguide.node import descent

    node = _node_with([])
    try:
        node.link.pinned = (1, 1, ("127.0.0.1", free_udp_port()))
        node.velocity_descent, node.descent_hold_ms = True, None

        def descend(ms, height, reading=None):
            if reading is not None:
                node.view.ground_ranges.append((ms, reading, height))
            descent.descend(node, State(ms, np.array([0.0, 0.0, height]), np.array([0.0, 0.0, -0.5])))
            return node._last_setpoint.vz

        assert descend(1000, 1.8, reading=1.5) == pytest.approx(0.5)
        assert descend(1020, 1.8, reading=0.9) == pytest.approx(descent.CRAWL_SPEED)  # the estimate a metre high
        assert node.events[-1]["event"] == "descent_crawl" and node.events[-1]["source"] == "distance sensor"
        assert descend(1040, 1.8, reading=1.2) == pytest.approx(descent.CRAWL_SPEED)  # crawling on
        node.crawl_since_ms = None
        assert descend(1060 + descent.RANGE_FRESH_MS + 20, 1.2) == pytest.approx(0.5)  # the reading is stale
        assert descend(1100 + descent.RANGE_FRESH_MS, 0.9) == pytest.approx(descent.CRAWL_SPEED)
        assert node.events[-1]["source"] == "estimate"
    finally:
        node.close()


def test_the_hold_judges_the_pad_on_the_last_second_not_on_one_wandering_estimate():
    """PX4's estimate wanders a few decimetres about the true position while the vehicle hovers
    over the pad: no single state is within 0.15 m and 0.1 m/s, their mean over a second is."""
    import numpy as np

    from mavguide.launcher import free_udp_port
    from mavguide.node import descent

    node = _node_with([])
    try:
        node.link.pinned = (1, 1, ("127.0.0.1", free_udp_port()))
        node.multicopter, node.velocity_descent, node.descent_hold_ms, node._t_zero_ms = True, True, 0, 0
        for k in range(60):
            sign = 1.0 if k % 2 else -1.0
            ms = 20 * k
            state = State(ms, np.array([0.3 * sign, -0.2 * sign, 2.0]), np.array([-0.3 * sign, 0.3 * sign, 0.0]))
            node.view.time_boot_ms = ms
            node.flown.append((ms / 1e3, state.r_enu, state.v_enu, False))
            descent.descend(node, state)
            if node.descent_hold_ms is None:
                break
        assert node.descent_hold_ms is None and 1.0 <= k * 0.02 <= 1.2  # down after a second of them
    finally:
        node.close()


def test_the_velocity_bias_is_the_mean_velocity_less_the_positions_fitted_rate():
    """Against numpy's own line fit, on noisy states; bounded; none over half a window."""
    import numpy as np

    from mavguide.node import descent

    rng = np.random.default_rng(5)
    times = np.arange(0.0, 1.0, 0.02)
    rate, bias = np.array([0.1, -0.05, -0.5]), np.array([0.25, -0.1, 0.2])
    positions = [np.array([1.0, 2.0, 3.0]) + rate * t + rng.normal(0, 0.01, 3) for t in times]
    velocities = [rate + bias + rng.normal(0, 0.02, 3) for _ in times]
    expected = [np.mean([v[a] for v in velocities]) - np.polyfit(times, [p[a] for p in positions], 1)[0]
                for a in range(2)]
    got = descent.velocity_bias(times.tolist(), positions, velocities)
    assert got[:2] == pytest.approx(expected, abs=1e-12) and got[2] == 0.0  # horizontal only
    assert got[:2] == pytest.approx(bias[:2], abs=0.05)
    wild = descent.velocity_bias(times.tolist(), positions, [v + np.array([3.0, 4.0, 0]) for v in velocities])
    assert float(np.hypot(*wild[:2])) == pytest.approx(descent.MAX_VELOCITY_BIAS)
    assert not descent.velocity_bias(times[:20].tolist(), positions[:20], velocities[:20]).any()  # 0.38 s


def _land_on_px4s_loop(node, bias_at):
    """The hold and the descent flown against PX4's loops: the velocity asked is MPC_XY_P (0.95/s)
    times the setpoint's horizontal offset plus the setpoint's velocity where the type_mask sends
    one, tracked (0.2 s lag) on a velocity estimate ``bias_at(t)`` m/s off the truth's; the position
    estimate is the truth. From where that loop stands still on the pad's setpoint (the bias over
    MPC_XY_P short of it), 2 m up; 50 Hz. Returns the hold's length (s) and where the vehicle met
    the ground (ENU offset from the pad)."""
    import numpy as np

    from mavguide.node import descent

    standing = -np.array([*bias_at(0.0), 0.0]) / 0.95
    position, velocity, held = node.pad + standing + np.array([0.0, 0.0, 2.0]), np.zeros(3), None
    for k in range(40 * 50):
        t, ms = 0.02 * k, 20 * k
        bias = np.array([*bias_at(t), 0.0])
        state = State(ms, position.copy(), velocity + bias)
        node.view.time_boot_ms = ms
        node.flown.append((t, state.r_enu, state.v_enu, False))
        descent.descend(node, state)
        if node.descent_hold_ms is None and held is None:
            held = t
        sp = node._last_setpoint
        feed = np.zeros(3) if sp.type_mask & 0b1000 else np.array([sp.vy, sp.vx, 0.0])  # NED -> ENU
        asked = 0.95 * (np.array([sp.y, sp.x, 0.0]) - position) * np.array([1.0, 1.0, 0.0]) + feed
        estimate = velocity + bias
        estimate = estimate + (asked - estimate) * 0.02 / 0.2
        velocity = np.array([*(estimate - bias)[:2], 0.0 if node.descent_hold_ms is not None else -sp.vz])
        position = position + 0.02 * velocity
        if position[2] <= node.pad[2]:
            return held, position - node.pad
    raise AssertionError("never met the ground")


def test_the_descent_holds_the_pad_on_the_position_px4_believes_not_its_biased_velocity():
    """PX4's horizontal velocity estimate read 0.24 m/s while its position stood still (SIH, speed
    factor 5): its P-only position loop held the vehicle 0.25 m off the setpoint, the velocity
    estimate stayed above the hold's 0.1 m/s and the hold ran out its 20 s; in the descent the bias
    turned (0.3, -0.35) m/s and the vehicle drifted off the pad. With the bias fed forward the
    hold ends within seconds and the vehicle meets the ground on the pad."""
    import numpy as np

    from mavguide.launcher import free_udp_port
    from mavguide.node.px4_rules import HOLD_MAX

    node = _node_with([])
    try:
        node.link.pinned = (1, 1, ("127.0.0.1", free_udp_port()))
        node.multicopter, node.velocity_descent, node.descent_hold_ms, node._t_zero_ms = True, True, 0, 0
        held, offset = _land_on_px4s_loop(node, lambda t: (0.24, 0.0) if t < 6.0 else (0.3, -0.35))
        assert held < 6.0 < HOLD_MAX, held
        assert float(np.hypot(offset[0], offset[1])) < 0.1, offset
        down = next(e for e in node.events if e["event"] == "descent_down")
        assert down["velocity_bias_enu"] == pytest.approx([0.24, 0.0], abs=0.02)  # what the hold found
    finally:
        node.close()


@pytest.mark.slow
@pytest.mark.integration
def test_bad_input_from_a_standard_vehicle_is_counted_and_the_rocket_still_lands():
    """plant_sim --standard-only through a relay that forges, once each in flight: a NaN state, a state
    an hour on, a TIMESYNC reply from the future, an ON_GROUND withdrawn by the next report (a
    flicker) and two ON_GROUND reports 8 km up (a false landing). Each is counted; the flight lands."""
    from test_node_link_faults import DOWN, fly

    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    forged: list[str] = []
    on, air = mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR

    def fault(direction, data, msgs):
        state = next((m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"), None)
        if direction != DOWN or state is None or state.time_boot_ms < 5_000 or len(forged) == 5:
            return [data]
        kind = ["nan", "jump", "future", "flicker", "false"][len(forged)]
        forged.append(kind)
        ms = state.time_boot_ms
        bad = {"nan": [mavlink.MAVLink_local_position_ned_message(ms + 1, math.nan, 0, 0, 0, 0, 0)],
               "jump": [mavlink.MAVLink_local_position_ned_message(ms + 3_600_000, 0, 0, -100, 0, 0, 0)],
               "future": [mavlink.MAVLink_timesync_message(5 * S, 2**62)],
               "flicker": [mavlink.MAVLink_extended_sys_state_message(0, on),
                           mavlink.MAVLink_extended_sys_state_message(0, air)],
               "false": [mavlink.MAVLink_extended_sys_state_message(0, on),
                         mavlink.MAVLink_extended_sys_state_message(0, on)]}[kind]
        return [data, *(m.pack(encoder) for m in bad)]

    code, summary, touchdown, _, err = fly(fault, plant_args=["--standard-only"])
    assert forged == ["nan", "jump", "future", "flicker", "false"]
    assert code == 0, err[-2000:]
    assert summary["vehicle_type"] == "px4" and summary["multicopter"] is False
    assert summary["outcome"] == "landed" and touchdown["eps_r"] < 1e-3
    assert summary["rejected_measurements"] >= 2 and summary["clock_jumps"] == 1
    assert summary["timesync_rejected"] >= 1 and summary["landed_flickers"] >= 1
    assert summary["false_landings"] >= 1
    assert summary["eps_source"].startswith("node: LOCAL_POSITION_NED before ground contact")


def test_timesync_and_the_states_read_the_same_clock_rate():
    """The states' stamps over the local time they are answered give the vehicle's clock rate
    independently of TIMESYNC: a simulator that keeps 2.6x of its speed factor 5 (a loaded
    machine) reads 2.6 on both."""
    ts = TimeSync()
    assert ts.state_rate is None
    vehicle, local = 100.0, 1.0
    for k in range(200):
        local += 0.02
        vehicle += 0.02 * 2.6
        ts.lead(vehicle - 0.01, local)  # a state stamped 10 ms of vehicle time ago, answered now
        if k % 10 == 0:
            _, ts1 = ts.request(int(local * S))
            assert ts.reply(int(vehicle * S), ts1, int(local * S) + 1000)
    assert ts.rate == pytest.approx(2.6, rel=1e-3)
    assert ts.state_rate == pytest.approx(2.6, rel=1e-3)


@pytest.mark.slow
@pytest.mark.integration
def test_the_sih_quad_profile_bounds_are_px4s_own_parameters():
    """The plan's thrust and tilt bounds are those PX4 reports (PARAM_REQUEST_READ) for its
    MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX and MPC_TILTMAX_AIR, and so are the other figures recorded."""
    from plant_sim.profile import PRESETS, SIH_PARAMS, SIH_PX4_PARAMS, sih_quad_bounds

    reason = px4_sih.skip_reason()
    if reason:
        pytest.skip(reason)
    with px4_sih.Px4Sih(px4_sih.free_instance(avoid=(6, 7))) as px4:
        values = px4_sih.read_params(px4.offboard_port, SIH_PARAMS)
    assert values == pytest.approx(SIH_PX4_PARAMS)
    profile = PRESETS["sih_quad"]
    assert {name: getattr(profile, name) for name in ("thrust_min", "thrust_max", "tilt_max_deg")} == \
        pytest.approx(sih_quad_bounds(values))
    assert profile.thrust_min > 0.0 and profile.thrust_max > 0.0 and profile.tilt_max_deg > 0.0


def _witness_after_hold(flown, hold_end: float, still_holding: bool = False):
    """The touchdown witness (r, v) of ``flown``, its hold over the pad ended at ``hold_end`` (or not)."""
    from mavguide.node import standard

    node = _node_with(flown)
    try:
        node.events.append({"event": "descent_down", "scenario_t": hold_end})
        if still_holding:
            node.descent_hold_ms = 1000
        _, r, v = standard.touchdown_state(node)
        return r, v
    finally:
        node.close()


def test_the_descents_hold_over_the_pad_is_no_contact():
    """The plan arrives at the terminal height fast and off the pad; the descent's hold brakes it
    to a stop in the air (down faster than half the landing speed for a second), holds, then goes
    down at the landing speed: the witness is that descent, not the plan's arrival before the hold."""

    flown = [(0.02 * k, 3.0 - 0.06 * k, -3.0, True) for k in range(50)]
    t = 1.0
    for k in range(50):  # the hold brakes 3 m/s down to a stop in a second
        flown.append((t, 2.0, -3.0 + 0.06 * k, False))
        t += 0.02
    hold_end = t + 2.0
    for _ in range(100):  # held, on the way to the pad
        flown.append((t, 1.9, 0.0, False))
        t += 0.02
    for _ in range(150):
        flown.append((t, 1.5, -0.5, False))
        t += 0.02
    for _ in range(50):
        flown.append((t, 0.4, 0.0, False))
        t += 0.02
    assert -_witness_after_hold(flown, hold_end)[1][2] == pytest.approx(0.5)
    # still holding when it stood on the ground: judged on all of it
    assert -_witness_after_hold(flown, hold_end, still_holding=True)[1][2] == pytest.approx(3.0)


def test_a_vehicle_that_sank_to_the_ground_while_it_held_is_judged_on_that_sink_not_the_plans_arrival():
    """PX4 at speed factor 5: the plan arrives at the terminal height at 3 m/s; the hold over the pad
    sinks for 20 s (PX4's vertical speed estimate is biased) until the vehicle stands on the
    ground, and the descent then never goes down. The vehicle was in the air for seconds after the
    arrival, so the arrival was no impact: the witness is the sink (once a state 8 m up at 3 m/s,
    a false "crashed")."""

    flown = [(0.02 * k, 11.0 - 0.06 * k, -3.0, True) for k in range(150)]  # 3 s down at 3 m/s to 2 m
    t, z = 3.0, 2.0
    for _ in range(1000):  # 20 s held, sinking at 0.08 m/s to 0.4 m
        flown.append((t, z, -0.08, False))
        t, z = t + 0.02, max(z - 0.0016, 0.4)
    hold_end = t
    for _ in range(100):  # the descent: already on the ground
        flown.append((t, 0.4, 0.0, False))
        t += 0.02
    r, v = _witness_after_hold(flown, hold_end)
    assert -v[2] == pytest.approx(0.08) and r[2] <= 2.0


def test_a_descent_whose_speed_estimate_is_noisy_is_still_a_descent():
    """PX4's vertical speed estimate in the descent dips below half the landing speed every few
    samples, never half a second above it: the height going down 0.5 m is the descent all the
    same, and its witness is the descent's, not the plan's fast arrival before it."""
    from mavguide.node import standard

    flown = [(0.02 * k, 3.0 - 0.06 * k, -3.0, True) for k in range(50)]
    t, z = 1.0, 2.0
    for k in range(200):  # 0.5 m/s down on average: 0.7, 0.7, 0.1 m/s estimated
        vz = -0.1 if k % 3 == 2 else -0.7
        flown.append((t, z, vz, False))
        t, z = t + 0.02, z + 0.02 * vz
    for _ in range(50):
        flown.append((t, z, 0.0, False))
        t += 0.02
    node = _node_with(flown)
    try:
        _, _, v = standard.touchdown_state(node)
        assert -v[2] == pytest.approx(0.7)
    finally:
        node.close()


def test_every_state_read_at_once_is_recorded_not_only_the_newest_it_answers():
    """A busy node reads several states in one step and answers the newest alone: the touchdown's
    witness is looked for among all of them (the fast one between is the contact's)."""
    import socket
    import time

    from mavguide.launcher import free_udp_port
    from mavguide.node.config import NodeConfig
    from mavguide.node.link import open_link
    from mavguide.node.node import GuidanceNode

    port = free_udp_port()
    config = NodeConfig(mavlink=f"udpin:127.0.0.1:{port}")
    node = GuidanceNode(config, open_link(config), log=lambda _t: None)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    try:
        node.use_standard(True, multicopter=True)
        node.link.pinned = (1, 1, vehicle.getsockname())
        node.flying = node.velocity_descent = True
        node._t_zero_ms = 1000
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        for ms, vz in ((2000, 0.5), (2020, 3.0), (2040, 0.4)):
            vehicle.sendto(mavlink.MAVLink_local_position_ned_message(ms, 0, 0, -1.0, 0, 0, vz).pack(mav),
                           ("127.0.0.1", port))
        time.sleep(0.1)
        node.step(0.2)
        assert [s[0] for s in node.flown] == pytest.approx([1.0, 1.02, 1.04])
        assert [-s[2][2] for s in node.flown] == pytest.approx([0.5, 3.0, 0.4])
    finally:
        node.close()
        vehicle.close()


def test_a_descent_that_went_down_briefly_before_the_ground_is_judged_on_that_descent():
    """The plan arrives fast and far off; the hold flies it over the pad; it goes down for less than
    STEADY_TIME and DROP before it stands still (PX4's height estimate sat high): the witness is
    that short descent, not the plan's arrival seconds before it."""
    from mavguide.node import standard

    flown = [(0.02 * k, 3.0 - 0.08 * k, -4.0, True) for k in range(50)]
    t = 1.0
    for _ in range(300):  # held over the pad for 6 s
        flown.append((t, 2.0, 0.0, False))
        t += 0.02
    hold_end = t
    for _ in range(10):  # 0.2 s at 0.6 m/s down, then on the ground
        flown.append((t, 1.95, -0.6, False))
        t += 0.02
    for _ in range(50):
        flown.append((t, 1.9, 0.0, False))
        t += 0.02
    node = _node_with(flown)
    try:
        node.events.append({"event": "descent_down", "scenario_t": hold_end})
        _, _, v = standard.touchdown_state(node)
        assert -v[2] == pytest.approx(0.6)
    finally:
        node.close()


def test_an_on_ground_report_while_a_multicopter_hovers_at_the_terminal_height_is_no_touchdown():
    """PX4 at speed factor 5 reported ON_GROUND while the quadrotor held 2 m over the pad (SIH's
    ground truth: it touched down seconds later, softly): not believed, counted; on the ground it is."""
    import numpy as np

    from mavguide.mavlink.vocabulary import MAV_LANDED_STATE_ON_GROUND
    from mavguide.node import standard

    node = _node_with([])
    try:
        node.use_standard(True, multicopter=True)
        node.pad = np.zeros(3)
        for height, believed in ((2.0, False), (0.3, True)):
            node.view.r_enu, node.view.v_enu = np.array([0.1, 0.0, height]), np.zeros(3)
            for _ in range(2):
                node.view._landed(MAV_LANDED_STATE_ON_GROUND)
            assert standard.landed(node) is believed
        assert node.false_landings == 1
    finally:
        node.close()


def test_an_on_ground_report_while_a_multicopter_still_goes_down_is_no_touchdown():
    """CI, PX4 at 2.8x: ON_GROUND from the hover on; the height estimate sat low, so the first
    states going down were "near the ground" at 0.2-0.5 m/s down. Believed there, the descent's
    states were too few to judge and the witness fell back to the plan's arrival (4 m/s, far off):
    "crashed", while SIH's ground truth had a soft touchdown. Going down it is still in the air;
    stopped, it stands on the ground, and the witness is the descent's speed."""
    import numpy as np

    from mavguide.mavlink.vocabulary import MAV_LANDED_STATE_ON_GROUND
    from mavguide.node import standard

    flown = [(0.02 * k, 3.0 - 0.08 * k, -4.0, True) for k in range(50)]  # the plan's arrival
    t = 1.0
    for _ in range(100):  # held over the pad, the estimate 1.4 m above it
        flown.append((t, 1.4, 0.0, False))
        t += 0.02
    hold_end = t
    node = _node_with(flown)
    try:
        node.use_standard(True, multicopter=True)
        node.pad = np.zeros(3)
        node.velocity_descent, node.descent_hold_ms, node.view.armed = True, None, True
        node.events.append({"event": "descent_down", "scenario_t": hold_end})
        for vz in (-0.2, -0.45, -0.5):
            node.view.r_enu, node.view.v_enu = np.array([0.1, 0.0, 1.38]), np.array([0.0, 0.0, vz])
            for _ in range(2):
                node.view._landed(MAV_LANDED_STATE_ON_GROUND)
            assert not standard.landed(node)
        for _ in range(100):  # 2 s down at the landing speed, then on the ground
            node.flown.append((t, np.array([0.1, 0.0, 1.4 - 0.5 * (t - hold_end)]), np.array([0.0, 0.0, -0.5]), False))
            t += 0.02
        for _ in range(20):
            node.flown.append((t, np.array([0.1, 0.0, 0.4]), np.array([0.0, 0.0, -0.05]), False))
            t += 0.02
        node.view.r_enu, node.view.v_enu = np.array([0.1, 0.0, 0.4]), np.array([0.0, 0.0, -0.05])
        for _ in range(2):
            node.view._landed(MAV_LANDED_STATE_ON_GROUND)
        assert standard.landed(node)
        assert node.false_landings == 3
        _, _, v = standard.touchdown_state(node)
        assert -v[2] == pytest.approx(0.5)
    finally:
        node.close()
