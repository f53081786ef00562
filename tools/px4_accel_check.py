"""What PX4 makes of an acceleration setpoint: steps flown on a real PX4 SIH, measured on its ground truth.

A fresh px4 ($PX4_SIH_DIR, docs/px4.md) climbs to 20 m on a position setpoint and hovers; then
each step of SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, type_mask 3135) is held for
1 s of vehicle time. The acceleration PX4 made is read from SIH's ground truth
(HIL_STATE_QUATERNION velocities, least-squares slope over the step's second half) with SIH's
own linear drag (SIH_KDV / SIH_MASS = 1 /s, which PX4 does not compensate) added back.

    PX4_SIH_DIR=... .venv/bin/python tools/px4_accel_check.py
"""
from __future__ import annotations

import sys
import time

import numpy as np
from pymavlink import mavutil

from plant_sim import px4_sih

STEPS = [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (2.0, 0.0, -3.0), (0.0, 0.0, -3.0), (0.0, 0.0, 2.0), (2.0, 0.0, 3.0)]
DRAG = 1.0  # SIH_KDV / SIH_MASS, 1/s


def main() -> int:
    reason = px4_sih.skip_reason()
    if reason:
        print(f"px4_accel_check: {reason}", file=sys.stderr)
        return 2
    instance = px4_sih.free_instance(avoid=(6, 7))
    truth = px4_sih.GroundTruth(19410 + instance)
    try:
        with px4_sih.Px4Sih(instance, speed=1.0) as px4:
            link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{px4.offboard_port}", source_system=245,
                                              source_component=191, dialect="common")
            link.wait_heartbeat(timeout=10)
            sysid = link.target_system

            def send(mask, p=(0, 0, 0), a=(0, 0, 0)):
                link.mav.set_position_target_local_ned_send(0, sysid, 1, 1, mask, *p, 0, 0, 0, *a, 0, 0)

            def hold(seconds, mask, p=(0, 0, 0), a=(0, 0, 0)):
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    send(mask, p, a)
                    link.recv_match(blocking=False)
                    time.sleep(0.02)

            hold(1.5, 3576, p=(0, 0, -20))
            link.mav.command_long_send(sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
            link.mav.command_long_send(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            hold(20.0, 3576, p=(0, 0, -20))
            print("step (NED setpoint)        made (ground truth + drag)   expected a_h (g - az)/g")
            for a in STEPS:
                t0 = truth.samples[-1][0]
                hold(1.0, 3135, a=a)
                made = _made(truth, t0)
                g = 9.80665
                expected = (a[0] * (g - a[2]) / g, a[1] * (g - a[2]) / g, a[2])
                print(f"{str(a):<26} ({made[0]:+.2f}, {made[1]:+.2f}, {made[2]:+.2f})        "
                      f"({expected[0]:+.2f}, {expected[1]:+.2f}, {expected[2]:+.2f})")
                hold(4.0, 3576, p=(0, 0, -20))
    finally:
        truth.close()
    return 0


def _made(truth: px4_sih.GroundTruth, t0: float) -> np.ndarray:
    s = np.array([x for x in truth.samples if t0 + 0.5 <= x[0] <= t0 + 1.0])
    t, v = s[:, 0], s[:, 4:7]
    slope = np.polyfit(t - t[0], v, 1)[0]
    return slope + DRAG * v.mean(axis=0)


if __name__ == "__main__":
    sys.exit(main())
