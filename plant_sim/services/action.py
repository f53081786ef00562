"""Action: arming and disarming (MAV_CMD_COMPONENT_ARM_DISARM) and flight modes
(SET_MODE, MAV_CMD_DO_SET_MODE).

The plant has two modes, PX4-encoded: OFFBOARD, entered only while a setpoint
stream runs (> 2 Hz), and Hold (AUTO.LOITER), where it starts and where the
setpoint-loss failsafe puts it. Disarming in flight needs the force value; arming is
temporarily rejected while the dynamics load (:mod:`plant_sim.kernels`).
"""
from __future__ import annotations

from mavguide.mavlink import px4_modes
from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.px4_modes import AutoSubMode, MainMode
from mavguide.mavlink.vocabulary import FORCE_ARM_DISARM
from plant_sim.routing import Origin
from plant_sim.services.base import Service, as_int

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
WARNING = mavlink.MAV_SEVERITY_WARNING


class ActionService(Service):
    @property
    def messages(self):
        return {"SET_MODE": self.on_set_mode}

    @property
    def commands(self):
        return {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self.arm, mavlink.MAV_CMD_DO_SET_MODE: self.set_mode}

    def request_mode(self, main: int, sub: int, wall: float, origin: Origin) -> tuple[int, str | None]:
        """Switch mode; returns the MAV_RESULT and, if refused, why.

        The source of the setpoint stream at the offboard entry becomes the vehicle's one
        controller until it leaves offboard (whoever asked for the mode: a ground station
        may switch a companion's vehicle): another source's setpoints are refused."""
        v = self.vehicle
        if main == MainMode.OFFBOARD:
            if not v.monitor.streaming(v.sim_time, wall, v.cfg.lockstep, v.params.value("COM_OF_LOSS_T")):
                return TEMP_REJECTED, "Offboard rejected: no setpoint stream >2 Hz"
            if v.state.mode != px4_modes.OFFBOARD or v.state.controller is None:
                v.state.controller = v.state.setpoint_source
            new = px4_modes.OFFBOARD
        elif (main, sub) == (MainMode.AUTO, AutoSubMode.LOITER):
            new = px4_modes.AUTO_LOITER
        else:
            return DENIED, (f"Mode {main}/{sub} unsupported (offboard {MainMode.OFFBOARD:d}, "
                            f"hold {MainMode.AUTO:d}/{AutoSubMode.LOITER:d})")
        if new != px4_modes.OFFBOARD:
            v.state.controller = None
        if new != v.state.mode:
            v.state.mode = new
            v.state_changed()
        if new == px4_modes.OFFBOARD and v.state.failsafe:
            v.state.failsafe = False
            v.state_changed()
        return ACCEPTED, None

    def on_set_mode(self, msg, origin: Origin, wall: float) -> None:
        if not self.vehicle.for_me(msg.target_system):
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.vehicle.say(WARNING, "SET_MODE needs the custom mode flag", "setmode", wall)
            return
        result, why = self.request_mode(*px4_modes.decode(msg.custom_mode), wall, origin)
        if why:
            self.vehicle.say(WARNING, why, "mode", wall)

    def set_mode(self, p, origin: Origin, wall: float):
        base, main, sub = as_int(p[0]), as_int(p[1]), as_int(p[2])
        if base is None or main is None or sub is None:
            return DENIED, []
        if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.vehicle.say(WARNING, "DO_SET_MODE needs param1 custom flag "
                             f"({mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED})", "mode", wall)
            return DENIED, []
        result, why = self.request_mode(main, sub, wall, origin)
        if why:
            self.vehicle.say(WARNING, why, "mode", wall)
        return result, []

    def arm(self, p, origin: Origin, wall: float):
        v = self.vehicle
        want = as_int(p[0])
        if want not in (0, 1):
            return DENIED, []
        if want == 1:
            if v.over:
                v.say(WARNING, "Arming denied: scenario is over", "arm", wall)
                return DENIED, []
            if v.kernels.loading:
                v.say(WARNING, "Arming denied: the dynamics are still loading", "arm", wall)
                return TEMP_REJECTED, []
            if not v.state.armed:
                v.state.armed = True
                v.say(mavlink.MAV_SEVERITY_INFO, "Armed")
                v.state_changed()
            return ACCEPTED, []
        if v.state.armed and v.flying and as_int(p[1]) != FORCE_ARM_DISARM:
            v.say(WARNING, f"Disarm denied: in flight (force {FORCE_ARM_DISARM})", "arm", wall)
            return DENIED, []
        if v.state.armed:
            v.state.armed = False
            v.say(mavlink.MAV_SEVERITY_INFO, "Disarmed")
            v.state_changed()
        return ACCEPTED, []
