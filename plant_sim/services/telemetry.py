"""Telemetry: what each stream message holds, message intervals, one-off requests.

MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL act on the streams of the
link the command came on (:mod:`plant_sim.streams`); MAV_CMD_REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION answer with the message
after the ACK.
"""
from __future__ import annotations

import math
import time

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.protocol_version import MAVLINK_MSG_ID_PROTOCOL_VERSION
from plant_sim import messages as mk
from plant_sim import streams as st
from plant_sim.routing import Origin
from plant_sim.services.base import Service, as_int

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED


class TelemetryService(Service):
    @property
    def commands(self):
        return {
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: self.get_home,
        }

    def build(self, mid: int) -> list:
        """The current message(s) of one stream id ([] if it is not a stream)."""
        v = self.vehicle
        ms = v.grid.ms(v.k)
        if mid == st.LOCAL_POSITION_NED:
            return [mk.local_position(ms, *v.reported_state())]
        if mid in st.PRIVATE and v.cfg.standard_only:
            return []
        if mid == st.ODOMETRY:
            prof = v.cfg.profile
            return [mk.odometry(v.grid.ns(v.k) // 1000, *v.reported_state(), v.thrust_dir, prof.sigma_r, prof.sigma_v)]
        if mid == st.TIMESYNC:
            return [mk.timesync(0, v.grid.ns(v.k))]  # a request, stamped with the frame's time
        if mid == st.NAMED_VALUE_FLOAT:
            out = [mk.named_float(ms, "scen_t", v.scenario_time())]
            if v.dyn.thrust_limit or v.cfg.profile.bounded:
                out.append(mk.named_float(ms, "thr_clip", float(v.clipping)))
            if v.held_ms is not None and v.flying:
                # Which setpoint flew the last step: the client measures its link's delay by it.
                out.append(mk.named_int(ms, "sp_ms", v.held_ms))
            out += [mk.named_float(ms, name, value) for name, value in v.td_report.items()]
            return out
        if mid in (st.GLOBAL_POSITION_INT, st.GPS_RAW_INT) and not v.reported_finite():
            return []  # no fix (a gps or baro fault): PX4 sends no global position either
        if mid == st.GLOBAL_POSITION_INT:
            return [mk.global_position(ms, *v.reported_state(), v.cfg.home)]
        if mid == st.ATTITUDE:
            return [mk.attitude(ms, v.thrust_dir)]
        if mid == st.ATTITUDE_QUATERNION:
            return [mk.attitude_quaternion(ms, v.thrust_dir)]
        if mid == st.EXTENDED_SYS_STATE:
            return [mk.extended_sys_state(v.landed_state())]
        if mid == st.GPS_RAW_INT:
            prof = v.cfg.profile
            return [mk.gps_raw_int(v.grid.ns(v.k) // 1000, *v.reported_state(), v.cfg.home, prof.sigma_r, prof.sigma_v)]
        if mid == st.SYS_STATUS:
            malformed, unknown = v.link_stats()
            armable = not v.over and v.kernels.done  # PREARM_CHECK healthy: what MAVSDK's is_armable reads
            return [mk.sys_status(v.identity, armable, malformed, v.state.rejected, unknown)]
        if mid == st.SYSTEM_TIME:
            return [mk.system_time(time.time_ns() // 1000, ms)]
        if mid == st.HOME_POSITION:
            return [mk.home_position(v.cfg.home, v.grid.ns(v.k) // 1000)]
        if mid == st.HEARTBEAT:
            return [v.heartbeat()]
        return []

    def set_interval(self, p, origin: Origin, wall: float):
        mid = as_int(p[0])
        if mid is None or not math.isfinite(p[1]):
            return DENIED, []
        ok = self.vehicle.streams[origin.link].set_interval(mid, p[1])
        return (ACCEPTED if ok else DENIED), []

    def get_interval(self, p, origin: Origin, wall: float):
        mid = as_int(p[0])
        if mid is None:
            return DENIED, []
        interval = self.vehicle.streams[origin.link].interval_us(mid)
        if interval is None:
            return DENIED, []
        if interval == 0:  # every frame
            interval = int(round(self.vehicle.grid.dt * 1e6))
        return ACCEPTED, [mk.message_interval(mid, interval)]

    def request_message(self, p, origin: Origin, wall: float):
        mid = as_int(p[0])
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return ACCEPTED, [self.autopilot_version()]
        if mid == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return ACCEPTED, [mk.protocol_version()]
        built = self.build(mid) if mid is not None else []
        return (ACCEPTED, built) if built else (DENIED, [])

    def autopilot_version(self):
        v = self.vehicle
        return mk.autopilot_version(v.identity.capabilities, v.cfg.instance + 1)

    def request_capabilities(self, p, origin: Origin, wall: float):
        return ACCEPTED, [self.autopilot_version()]

    def get_home(self, p, origin: Origin, wall: float):
        return ACCEPTED, self.build(st.HOME_POSITION)
