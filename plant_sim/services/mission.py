"""Mission protocol: the plant flies no missions.

MISSION_REQUEST_LIST gets an empty MISSION_COUNT, MISSION_CLEAR_ALL is accepted,
an upload (MISSION_COUNT) is refused with MAV_MISSION_UNSUPPORTED, so that
ground stations finish their mission download and upload at once.
"""
from __future__ import annotations

from mavguide.mavlink.dialect import mavlink
from plant_sim import messages as mk
from plant_sim.routing import Origin
from plant_sim.services.base import Service


class MissionService(Service):
    @property
    def messages(self):
        return {"MISSION_REQUEST_LIST": self.on_request_list, "MISSION_CLEAR_ALL": self.on_clear_all,
                "MISSION_COUNT": self.on_upload}

    def on_request_list(self, msg, origin: Origin, wall: float) -> None:
        if self.vehicle.for_me(msg.target_system, msg.target_component):
            self.vehicle.reply(mk.mission_count(origin.src, msg.mission_type), origin)

    def on_clear_all(self, msg, origin: Origin, wall: float) -> None:
        if self.vehicle.for_me(msg.target_system, msg.target_component):
            self.vehicle.reply(mk.mission_ack(origin.src, mavlink.MAV_MISSION_ACCEPTED, msg.mission_type), origin)

    def on_upload(self, msg, origin: Origin, wall: float) -> None:
        if self.vehicle.for_me(msg.target_system, msg.target_component):
            self.vehicle.reply(mk.mission_ack(origin.src, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type),
                               origin)
