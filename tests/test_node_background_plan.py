"""The setpoint stream of a standard multicopter goes on at its rate while bounded plans are searched.

PX4 leaves offboard when the setpoints pause longer than COM_OF_LOSS_T (1 s of wall time); the
bounded search (up to 16 fixed-time plans) takes 50-340 ms on this machine and more under load.
A real UDP vehicle (pymavlink) streams a hover's LOCAL_POSITION_NED at 50 Hz and times every
setpoint that reaches it, while the node lands from there with the SIH quadrotor's bounds.
"""
from __future__ import annotations

import socket
import threading
import time

import numpy as np

from mavguide.guidance.closed_loop import background
from mavguide.guidance.closed_loop.engine import EngineSettings
from mavguide.guidance.closed_loop.law import GuidanceSettings
from mavguide.guidance.planning.algorithm1 import warm_up
from mavguide.launcher import free_udp_port
from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
from mavguide.model.frames import enu_to_ned
from mavguide.node.config import NodeConfig
from mavguide.node.link import open_link
from mavguide.node.node import GuidanceNode
from plant_sim.profile import SIH_PX4_PARAMS, SIH_QUAD, sih_quad_bounds

STATE_RATE = 50.0  # Hz of the vehicle's LOCAL_POSITION_NED
HOVER = np.array([20.0, -30.0, 40.0])  # ENU m from the pad
FLIGHT = 4.0  # s wall of the landing measured (four bounded searches: one per BOUNDS_SEARCH_PERIOD)
#: s a setpoint may come later than the state period: the scheduling of a loaded two-core machine (with
#: no plan searched at all, the same stream's longest gap was 30-40 ms at a load average of 20)
SLACK = 0.05


class Vehicle:
    """A hovering PX4-like multicopter on a real UDP socket: its states at STATE_RATE, a heartbeat
    (armed, offboard) and EXTENDED_SYS_STATE (in air); the arrival time of every setpoint."""

    def __init__(self, node_port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.002)
        self.node = ("127.0.0.1", node_port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.setpoints: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def address(self):
        return self.sock.getsockname()

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()

    def _send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.node)

    def _run(self) -> None:
        begin = time.monotonic()
        x, y, z = enu_to_ned(HOVER)
        sent = 0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - begin >= sent / STATE_RATE:
                ms = 10_000 + int(1000 * (now - begin))
                if sent % 10 == 0:
                    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    self._send(mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, armed, px4_modes.OFFBOARD,
                        mavlink.MAV_STATE_ACTIVE, 3))
                    self._send(mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_IN_AIR))
                self._send(mavlink.MAVLink_local_position_ned_message(ms, x, y, z, 0.0, 0.0, 0.0))
                sent += 1
            try:
                data, _ = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    self.setpoints.append(time.monotonic())


def test_the_setpoints_keep_their_rate_while_bounded_plans_are_searched():
    warm_up()  # as the node does before the climb
    background.warm_up()
    port = free_udp_port()
    engine = EngineSettings(**sih_quad_bounds(SIH_PX4_PARAMS))
    config = NodeConfig(mavlink=f"udpin:127.0.0.1:{port}", guidance=GuidanceSettings(engine=engine), vehicle=SIH_QUAD)
    node = GuidanceNode(config, open_link(config), log=lambda _t: None)
    try:
        vehicle = Vehicle(port)
        node.link.pinned = (1, 1, vehicle.address)
        with vehicle:
            node.use_standard(True, multicopter=True)
            node.aim(np.zeros(3))
            node.climb_target = enu_to_ned(HOVER)
            node.wait_for_state()
            node.stream_for(0.5)  # the hover's position setpoint, as after the climb
            began = time.monotonic()
            node.start_landing()
            node.first_plan()
            while time.monotonic() - began < FLIGHT:
                node.step(0.05)
            ended = time.monotonic()
        arrivals = np.array([t for t in vehicle.setpoints if began <= t <= ended])
    finally:
        node.close()
    searches = [s for s in node.guidance.stats.compute_s if s > 0.01]  # a bounded search's plan (with its time)
    gaps = np.diff(np.concatenate([[began], arrivals, [ended]]))
    assert node.guidance.stats.bounded_plans > 0 and len(searches) >= 2, node.guidance.stats
    # the stream never paused longer than a state period and the machine's scheduling, nor (a search
    # longer than that: a loaded machine) for as long as a search took, as on the setpoint loop it would
    assert gaps.max() <= 1.0 / STATE_RATE + SLACK, (gaps.max(), sorted(gaps)[-5:], searches)
    if max(searches) > 1.0 / STATE_RATE + SLACK:
        assert gaps.max() < max(searches), (gaps.max(), searches)
