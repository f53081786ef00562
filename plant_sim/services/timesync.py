"""Time synchronisation: TIMESYNC requests answered with the sim time (ns)."""
from __future__ import annotations

from plant_sim import messages as mk
from plant_sim.routing import Origin
from plant_sim.services.base import Service


class TimesyncService(Service):
    @property
    def messages(self):
        return {"TIMESYNC": self.on_timesync}

    def on_timesync(self, msg, origin: Origin, wall: float) -> None:
        if msg.tc1 == 0:  # a request; tc1 != 0 would be a reply to a request we never sent
            v = self.vehicle
            v.reply(mk.timesync(max(v.grid.ns(v.k), 1), msg.ts1), origin)
