"""Offboard: SET_POSITION_TARGET_LOCAL_NED acceleration setpoints and the
setpoint-loss failsafe.

An accepted setpoint becomes the vehicle's thrust command (used while armed in
OFFBOARD) and, in lockstep, answers the waiting frame: it steps the vehicle when it echoes
the frame's time_boot_ms, or (``--lockstep-trigger setpoint``, for clients that echo nothing)
whatever it carries.
A refused one is counted (SYS_STATUS) and explained by a rate-limited STATUSTEXT; so
is one from anybody but the controller that entered offboard (one controller at a
time, like a PX4 vehicle flown by one companion), or but the one named
(``--offboard-controller SYSID:COMPID``).
The checks themselves live in :mod:`plant_sim.setpoints`.
"""
from __future__ import annotations

from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
from plant_sim.config import COMPID, SETPOINT
from plant_sim.routing import Origin
from plant_sim.services.base import Service
from plant_sim.setpoints import Rejection, check_setpoint


class OffboardService(Service):
    @property
    def messages(self):
        return {"SET_POSITION_TARGET_LOCAL_NED": self.on_setpoint}

    def on_setpoint(self, msg, origin: Origin, wall: float) -> None:
        v = self.vehicle
        checked = check_setpoint(msg, v.cfg.sysid, COMPID)
        if isinstance(checked, Rejection):
            v.state.rejected += 1
            v.say(mavlink.MAV_SEVERITY_WARNING, checked.text, "sp-" + checked.key, wall)
            return
        source = (origin.src, origin.link, origin.addr)
        named = v.cfg.offboard_controller
        controller = v.state.controller
        if (named is not None and origin.src != named) or (controller is not None and source != controller):
            v.state.rejected += 1  # the vehicle is flown by the one that entered offboard
            v.say(mavlink.MAV_SEVERITY_WARNING, "Setpoint refused: another controller flies", "sp-foreign", wall)
            return
        v.state.setpoint, v.state.setpoint_ms, v.state.setpoint_source = checked, msg.time_boot_ms, source
        v.monitor.record(v.sim_time, wall)
        if v.cfg.lockstep and (v.cfg.lockstep_trigger == SETPOINT or msg.time_boot_ms == v.grid.ms(v.k)):
            v.advance(wall)

    def check_loss(self, wall: float) -> None:
        """Setpoint-loss failsafe: OFFBOARD without a setpoint for COM_OF_LOSS_T switches to Hold
        (in real-time mode COM_OF_LOSS_T of both sim and wall time, in lockstep of wall time)."""
        v = self.vehicle
        if v.state.mode != px4_modes.OFFBOARD:
            return
        timeout = v.params.value("COM_OF_LOSS_T")
        if not v.monitor.lost(v.sim_time, wall, v.cfg.lockstep, timeout):
            return
        v.state.mode = px4_modes.AUTO_LOITER
        v.state.controller = None
        if v.state.armed and v.flying:
            v.state.failsafe = True
            v.say(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe: no setpoint for {timeout:g}s, hold vel")
        else:
            v.say(mavlink.MAV_SEVERITY_WARNING, "Offboard: setpoints stopped, mode HOLD")
        v.state_changed()
