"""Parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

The table is :func:`plant_sim.params.build_params`. A refused PARAM_SET is
explained by STATUSTEXT and answered with the unchanged value (if the name
exists); an accepted one is broadcast on every link.
"""
from __future__ import annotations

import dataclasses
import logging

from mavguide.mavlink.dialect import mavlink
from plant_sim import messages as mk
from plant_sim.routing import Origin
from plant_sim.services.base import Service

log = logging.getLogger(__name__)


class ParamService(Service):
    @property
    def messages(self):
        return {"PARAM_REQUEST_LIST": self.on_request_list, "PARAM_REQUEST_READ": self.on_request_read,
                "PARAM_SET": self.on_set}

    def _value(self, index: int):
        params = self.vehicle.params
        param = params.by_index(index)
        assert param is not None  # the callers pass the index of an existing parameter
        wire = self.vehicle.identity.param_wire(param.value, param.integer)
        return mk.param_value(param.name, wire, len(params), index)

    def on_request_list(self, msg, origin: Origin, wall: float) -> None:
        if self.vehicle.for_me(msg.target_system, msg.target_component):
            for i in range(len(self.vehicle.params)):
                self.vehicle.reply(self._value(i), origin)

    def on_request_read(self, msg, origin: Origin, wall: float) -> None:
        if not self.vehicle.for_me(msg.target_system, msg.target_component):
            return
        params = self.vehicle.params
        if msg.param_index >= 0:
            index = msg.param_index if params.by_index(msg.param_index) else None
        else:
            index = params.index(msg.param_id) if params.get(msg.param_id) else None
        if index is None:
            self.vehicle.say(mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {msg.param_id!s:.16}", "param", wall)
            return
        self.vehicle.reply(self._value(index), origin)

    def on_set(self, msg, origin: Origin, wall: float) -> None:
        if not self.vehicle.for_me(msg.target_system, msg.target_component):
            return
        v, name = self.vehicle, str(msg.param_id)
        why = v.params.try_set(name, v.identity.param_from_wire(msg.param_value, msg.param_type))
        if why is not None:
            # Rate-limited per known parameter (each refusal explained), and once for all unknown names.
            key = f"param-{name}" if v.params.get(name) else "param"
            v.say(mavlink.MAV_SEVERITY_WARNING, f"Param set refused: {why}"[:50], key, wall)
            if v.params.get(name):
                v.reply(self._value(v.params.index(name)), origin)
            return
        if name == "THR_LIMIT":
            v.dyn = dataclasses.replace(v.dyn, thrust_limit=v.params.value(name) or None)
        log.info("param %s = %g", name, v.params.value(name))
        v.send(self._value(v.params.index(name)))  # a change is broadcast
