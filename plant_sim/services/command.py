"""Command protocol: COMMAND_LONG and COMMAND_INT dispatch, exactly one COMMAND_ACK.

A command addressed to this vehicle is answered by one COMMAND_ACK, whatever
happens: UNSUPPORTED if no service handles it, FAILED if its handler raises.
Messages a command produces (e.g. the one asked for by MAV_CMD_REQUEST_MESSAGE)
follow the ACK. A command for another system or component is not answered.
"""
from __future__ import annotations

import logging

from mavguide.mavlink.dialect import mavlink
from plant_sim import messages as mk
from plant_sim.routing import Origin
from plant_sim.services.base import CommandHandler, Service

log = logging.getLogger(__name__)


class CommandService(Service):
    """Dispatches commands to the handlers of ``services``."""

    def __init__(self, vehicle, services: list[Service]):
        super().__init__(vehicle)
        self._commands: dict[int, CommandHandler] = {}
        for service in services:
            for command, handler in service.commands.items():
                if command in self._commands:
                    raise ValueError(f"command {command} handled twice")
                self._commands[command] = handler

    @property
    def messages(self):
        return {"COMMAND_LONG": self.on_command_long, "COMMAND_INT": self.on_command_int}

    def on_command_long(self, msg, origin: Origin, wall: float) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._dispatch(msg, params, origin, wall)

    def on_command_int(self, msg, origin: Origin, wall: float) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._dispatch(msg, params, origin, wall)

    def _dispatch(self, msg, params, origin: Origin, wall: float) -> None:
        if not self.vehicle.for_me(msg.target_system, msg.target_component):
            return  # for another system or component: not ours to answer
        handler = self._commands.get(msg.command)
        extra: list = []  # messages sent after the COMMAND_ACK
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if handler is not None:
            try:
                result, extra = handler([float(x) for x in params], origin, wall)
            except Exception as exc:
                log.warning("command %d failed: %s", msg.command, exc)
                result, extra = mavlink.MAV_RESULT_FAILED, []
        log.info("%s link: command %d from %d/%d -> result %d", origin.link, msg.command, *origin.src, result)
        self.vehicle.reply(mk.command_ack(msg.command, result, origin.src), origin)
        for m in extra:
            self.vehicle.reply(m, origin)
