"""Open-loop lockstep flights through MAVLink, and lockstep determinism.

The plan is made in the test, independently of the plant: a zero-order-hold control
sequence for the known gusts, found by iterating closed-form minimum-energy
solutions of the double integrator with the perturbation frozen along the previous
trajectory (the idea of Algorithm 1, on the ZOH grid itself). Propagation for the
plan uses fixed-step RK4 (split at gust switches) and the final check an
independent DOP853 integration at rtol 1e-13 of exactly the float32 setpoints the
plant received.
"""
from __future__ import annotations

import json
import time
from itertools import pairwise

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from scipy.integrate import solve_ivp
from support.plant import PlantClient, PlantProcess

from mavguide.model.gusts import GustProfile
from mavguide.model.physics import perturbation
from mavguide.model.vehicle import FALCON9, G0

pytestmark = pytest.mark.timeout(60)

RATE = 50.0
DT = 1.0 / RATE
R0 = np.array([300.0, -200.0, 9000.0])
V0 = np.array([-30.0, 20.0, -400.0])
RF = np.zeros(3)
VF = np.array([0.0, 0.0, -0.1])
T_FINAL = 44.5  # s, close to the paper's mean optimal manoeuvre time
FREE_FALL = (0.0, 0.0, G0)  # a_sp = g0 down is zero thrust: what follows the plan


# ----------------------------------------------------------------------------- the plan
def _rk4(y, h, u, wind):
    def f(s):
        return np.concatenate([s[3:], perturbation(s[:3], s[3:], wind, FALCON9) + u])

    k1 = f(y)
    k2 = f(y + 0.5 * h * k1)
    k3 = f(y + 0.5 * h * k2)
    k4 = f(y + h * k3)
    return y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def propagate_rk4(u, gusts):
    """States at the step boundaries under the ZOH thrust ``u`` (N, 3)."""
    y = np.concatenate([R0, V0])
    out = [y]
    for k, uk in enumerate(u):
        t0, t1 = k * DT, (k + 1) * DT
        cuts = [t0, *gusts.switches_between(t0, t1).tolist(), t1]
        for a, b in pairwise(cuts):
            y = _rk4(y, b - a, uk, gusts.at(np.asarray(0.5 * (a + b))))
        out.append(y)
    return np.array(out)


def plan_zoh(gusts, tol=1e-6, max_iter=20):
    """ZOH thrust (ENU), linear in time per axis, landing at (RF, VF) at T_FINAL.

    ``u_k = lam1 * b_k + lam2 * dt`` is the minimum-energy control of the double
    integrator (``b_k`` = effect of a unit step-k acceleration on ``r(T)``); the six
    ``lam`` are found by shooting through the perturbed model with Broyden's method,
    starting from the double integrator's exact Jacobian (the Gram matrix).
    """
    n = int(round(T_FINAL * RATE))
    t_k = np.arange(n) * DT
    b = DT * (T_FINAL - t_k - 0.5 * DT)
    gram = np.array([[b @ b, DT * b.sum()], [DT * b.sum(), n * DT * DT]])
    jac = np.kron(gram, np.eye(3))  # d(r_T, v_T) / d(lam1, lam2) of the double integrator
    # First guess: the double integrator under constant standard gravity.
    rhs = np.concatenate([RF - R0 - V0 * T_FINAL + 0.5 * G0 * T_FINAL**2 * np.array([0, 0, 1.0]),
                          VF - V0 + G0 * T_FINAL * np.array([0, 0, 1.0])])
    lam = np.linalg.solve(jac, rhs)
    err_old = step = None
    for _ in range(max_iter):
        u = np.outer(b, lam[:3]) + DT * lam[3:]
        states = propagate_rk4(u, gusts)
        err = np.concatenate([states[-1, :3] - RF, states[-1, 3:] - VF])
        if np.max(np.abs(err)) < tol:
            break
        if err_old is not None:  # Broyden's rank-one update of the Jacobian
            jac += np.outer(err - err_old - jac @ step, step) / (step @ step)
        step = -np.linalg.solve(jac, err)
        lam, err_old = lam + step, err
    else:
        raise AssertionError(f"plan did not converge: {err}")
    assert np.all(states[:-1, 2] > 0.0), "the plan must stay above the ground"
    return u


def setpoints_ned(u_enu):
    """ZOH thrust (ENU) -> the float32 acceleration setpoints (NED) on the wire."""
    sp = np.column_stack([u_enu[:, 1], u_enu[:, 0], -u_enu[:, 2] + G0])
    return sp.astype(np.float32).astype(float)


def thrust_from_setpoint(sp_ned):
    return np.array([sp_ned[1], sp_ned[0], -(sp_ned[2] - G0)])


def reference_touchdown(sp, gusts):
    """Independent high-accuracy flight of the ZOH setpoints; the touchdown state."""
    y = np.concatenate([R0, V0])
    def ground(_t, s):
        return s[2]

    ground.terminal, ground.direction = True, -1.0
    for k in range(10 * len(sp)):
        u = thrust_from_setpoint(sp[k] if k < len(sp) else FREE_FALL)
        t0, t1 = k * DT, (k + 1) * DT
        cuts = [t0, *gusts.switches_between(t0, t1).tolist(), t1]
        for a, b in pairwise(cuts):
            w = gusts.at(np.asarray(0.5 * (a + b)))
            sol = solve_ivp(lambda _t, s, w=w, u=u: np.concatenate([s[3:], perturbation(s[:3], s[3:], w, FALCON9) + u]),
                            (a, b), y, method="DOP853", rtol=1e-13, atol=1e-12, events=ground)
            if sol.t_events[0].size:
                return float(sol.t_events[0][0]), sol.y_events[0][0]
            y = sol.y[:, -1]
    raise AssertionError("no touchdown")


# ----------------------------------------------------------------------------- the client
def fly_lockstep(client: PlantClient, sp, max_frames: int | None = None):
    """Stream, switch to offboard, arm, then answer every frame with its setpoint.

    Returns the frames ``(time_boot_ms, scen_t, x, y, z, vx, vy, vz)`` seen.
    """
    lpn = client.recv("LOCAL_POSITION_NED", 10.0)
    for _ in range(3):  # pre-arm: lockstep still advances sim time, dynamics frozen
        client.setpoint(lpn.time_boot_ms, sp[0])
        lpn = client.recv("LOCAL_POSITION_NED", 2.0, lambda m, ms=lpn.time_boot_ms: m.time_boot_ms != ms)
    client.setpoint(lpn.time_boot_ms + 1, sp[0])  # not an echo: accepted, time stays
    assert client.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6).result == 0
    assert client.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    scen, frames = {}, []
    types = ["LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT"]
    while max_frames is None or len(frames) < max_frames:
        m = client.recv(types, 5.0)
        assert m is not None, "the plant stopped answering"
        if m.get_type() == "NAMED_VALUE_FLOAT":
            if m.name == "td_t":
                client.after_touchdown = client.collect(0.3)  # before --exit-on-touchdown exits
                break
            if m.name == "scen_t":
                scen[m.time_boot_ms] = m.value
            continue
        s = scen[m.time_boot_ms]  # scen_t precedes LOCAL_POSITION_NED in a frame
        frames.append((m.time_boot_ms, s, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        j = 0 if s < 0 else int(round(s * RATE))
        client.setpoint(m.time_boot_ms, sp[j] if j < len(sp) else FREE_FALL)
    return frames


LAST_CLIENT = []


def run_flight(args, sp, max_frames=None):
    plant = PlantProcess(["--lockstep", "--exit-on-touchdown", *args])
    client = PlantClient(plant.offboard_port)
    LAST_CLIENT[:] = [client]
    try:
        plant.start()
        try:
            frames = fly_lockstep(client, sp, max_frames)
        except AssertionError as exc:
            raise AssertionError(f"{exc}\nplant stderr:\n{plant.stderr()[-3000:]}") from None
        if max_frames is None:
            plant.proc.wait(10.0)
            assert plant.proc.returncode == 0, plant.stderr()
        out = plant.stdout().splitlines()
        return frames, out, plant.stderr()
    finally:
        plant.stop()
        client.close()
        plant._dir.cleanup()


# ----------------------------------------------------------------------------- tests
def test_open_loop_windless_flight_matches_independent_integration():
    gusts = GustProfile.calm()
    sp = setpoints_ned(plan_zoh(gusts))
    frames, out, err = run_flight(["--wind", "none"], sp)
    assert len(out) == 1, "stdout holds exactly the touchdown line"
    event = json.loads(out[0])
    assert event["event"] == "touchdown"
    # The first frame flown is exactly (r0, v0) at scen_t = 0 (float32 on the wire).
    first = next(f for f in frames if f[1] == 0.0)
    assert first[2:] == tuple(np.float32([R0[1], R0[0], -R0[2], V0[1], V0[0], -V0[2]]).tolist())
    t_ref, y_ref = reference_touchdown(sp, gusts)
    # Same ODE, same ZOH inputs, two integrations at rtol <= 1e-11: they agree to
    # ~1e-9 m; 1e-6 m leaves margin and is still 1000x below the 1 mm requirement.
    assert event["t"] == pytest.approx(t_ref, abs=1e-8)
    assert np.allclose(event["r_enu"], y_ref[:3], atol=1e-6)
    assert np.allclose(event["v_enu"], y_ref[3:], atol=1e-6)
    # And the plan lands: its only errors are the RK4 plan model (h^4 ~ 1e-7 relative)
    # and float32 setpoints (~1e-6 m/s^2 over 44 s: ~1 mm).
    assert event["eps_r"] < 0.02 and event["eps_v"] < 0.005
    assert "Touchdown" in err
    after = LAST_CLIENT[0].after_touchdown
    hb = [m for m in after if m.get_type() == "HEARTBEAT"]
    assert hb and hb[-1].base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED  # on the ground, armed, as PX4 ...
    assert "auto-disarm" in err  # ... until its auto-disarm, before the exit
    assert any(m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
               for m in after)
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("Touchdown") for m in after)


def test_open_loop_flight_with_known_gusts_lands(tmp_path):
    wind_file = tmp_path / "wind.json"
    # The plant writes the gust profile it flies; the plan uses that very file.
    with PlantProcess(["--wind", "uni", "--seed", "11", "--write-wind", str(wind_file)]):
        deadline = time.monotonic() + 10.0
        while not wind_file.exists() or not wind_file.read_text().endswith("\n"):
            assert time.monotonic() < deadline
            time.sleep(0.05)
    gusts = GustProfile.from_dict(json.loads(wind_file.read_text()))
    assert gusts.switches_between(0.0, T_FINAL).size >= 3
    sp = setpoints_ned(plan_zoh(gusts))
    frames, out, err = run_flight(["--wind-file", str(wind_file)], sp)
    event = json.loads(out[0])
    assert event["t"] == pytest.approx(T_FINAL, abs=1e-3)
    assert event["eps_r"] < 0.02 and event["eps_v"] < 0.005


def test_open_loop_algorithm1_plan_with_known_gusts_lands(tmp_path):
    from mavguide.guidance.planning.algorithm1 import plan_landing
    from mavguide.model.frames import control_to_setpoint_ned
    from mavguide.model.physics import Environment

    wind_file = tmp_path / "wind.json"
    with PlantProcess(["--wind", "any", "--seed", "12", "--write-wind", str(wind_file)]):
        deadline = time.monotonic() + 10.0
        while not wind_file.exists() or not wind_file.read_text().endswith("\n"):
            assert time.monotonic() < deadline
            time.sleep(0.05)
    gusts = GustProfile.from_dict(json.loads(wind_file.read_text()))
    plan = plan_landing(R0, V0, RF, VF, Environment(gusts=gusts))
    assert plan.success
    # Each step holds the plan's mean control over the step: the velocity change
    # of the linear control is then exact, and the position error of the hold is
    # a1 dt^3 / 12 per step, |a1| dt^2 T / 12 ~ 1e-4 m in all (|a1| ~ 0.1 m/s^3).
    steps = int(np.ceil(plan.T * RATE))
    mid = (np.arange(steps) + 0.5) * DT
    sp = control_to_setpoint_ned(plan.control(np.minimum(mid, plan.T))).astype(np.float32).astype(float)
    frames, out, err = run_flight(["--wind-file", str(wind_file)], sp)
    event = json.loads(out[0])
    bound = 10 * np.linalg.norm(plan.a1) * DT**2 * plan.T / 12.0 + 1e-4  # 10x: float32 setpoints
    assert event["eps_r"] < bound
    # The pad is crossed at 0.1 m/s, so an altitude error dz shifts touchdown by
    # dz / 0.1 and, under the final net deceleration, the velocity by a_net dz / 0.1.
    dt_bound = bound / 0.1
    a_net = np.linalg.norm(plan.forcing.at_time(plan.T)[0] + plan.control(plan.T))
    assert event["t"] == pytest.approx(plan.T, abs=dt_bound)
    assert event["eps_v"] < a_net * dt_bound + 1e-3


def test_lockstep_runs_are_deterministic():
    sp = setpoints_ned(np.tile([0.5, -0.3, 30.0], (400, 1)))
    args = ["--wind", "any", "--seed", "5", "--r0", "0", "0", "9000"]
    a, _, _ = run_flight(args, sp, max_frames=300)
    b, _, _ = run_flight(args, sp, max_frames=300)
    assert len(a) == len(b) == 300
    # Bit-identical trajectories and stamps (keyed by time_boot_ms: a wall-clock
    # re-send of a waiting frame may duplicate one).
    a, b = dict((f[0], f) for f in a), dict((f[0], f) for f in b)
    assert a == b
    flown = [f for f in a.values() if f[1] >= 0]
    assert len(flown) > 200 and flown[-1][4] > -9000.0 + 1.0  # it moved (z up = -d)


def test_lockstep_loss_failsafe_and_thrust_clip_telemetry():
    """In lockstep the loss timeout is wall time; a clipped thrust is reported."""
    plant = PlantProcess(["--lockstep", "--loss-timeout", "0.4", "--thrust-limit", "15"])
    client = PlantClient(plant.offboard_port)
    try:
        plant.start()
        sp = setpoints_ned(np.tile([0.0, 0.0, 20.0], (50, 1)))  # 20 m/s^2 > the 15 limit
        frames = fly_lockstep(client, sp, max_frames=20)
        assert len(frames) == 20
        t_stop = time.monotonic()
        msgs = client.collect(1.0)
        clip = [m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "thr_clip"]
        assert clip and set(clip) == {1.0}
        texts = [m for m in msgs if m.get_type() == "STATUSTEXT"]
        critical = [m for m in texts if m.severity == mavlink2.MAV_SEVERITY_CRITICAL]
        assert critical and "Failsafe" in critical[0].text
        hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        assert hb[-1].system_status == mavlink2.MAV_STATE_CRITICAL
        assert "Thrust limit" in plant.stderr()
        # Sim time stood still while waiting: every re-sent frame is the last one.
        last = {m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"}
        assert last == {frames[-1][0] + 20}
        assert time.monotonic() - t_stop < 2.0
    finally:
        plant.stop()
        client.close()
        plant._dir.cleanup()
