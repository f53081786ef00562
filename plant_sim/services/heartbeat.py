"""Heartbeat protocol: a new peer is greeted at once.

A client that waits for a HEARTBEAT before it starts should not wait for the
next 1 Hz one (the periodic HEARTBEAT is a wall-clock stream of
:mod:`plant_sim.services.telemetry`).
"""
from __future__ import annotations

import logging

from plant_sim.routing import Origin
from plant_sim.services.base import Service

log = logging.getLogger(__name__)


class HeartbeatService(Service):
    def __init__(self, vehicle) -> None:
        super().__init__(vehicle)
        self._peers_seen: set = set()

    @property
    def messages(self):
        return {"HEARTBEAT": self.on_heartbeat}

    def on_heartbeat(self, msg, origin: Origin, wall: float) -> None:
        key = (origin.link, origin.addr, origin.src)
        if key not in self._peers_seen:
            self._peers_seen.add(key)
            log.info("%s link: peer %d/%d at %s:%d (type %d)", origin.link, *origin.src, *origin.addr, msg.type)
            self.vehicle.reply(self.vehicle.heartbeat(), origin)
