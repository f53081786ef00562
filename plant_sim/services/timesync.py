"""Time synchronisation (MAVLink TIMESYNC), as PX4 does it.

A request (tc1 = 0) from anybody, whatever its target fields, is answered at once on the
link and to the address it came from: tc1 = the vehicle's clock now (ns, sim time,
:meth:`~plant_sim.vehicle.PlantVehicle.clock_ns`), ts1 echoed. The vehicle's own requests
go out at 10 Hz of sim time on the offboard link (a stream, :mod:`plant_sim.streams`);
the replies to them (tc1 != 0) are taken and not used.
"""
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
            v.reply(mk.timesync(max(v.clock_ns(wall), 1), msg.ts1), origin)
