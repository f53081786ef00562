"""What every microservice of the plant has: the vehicle it serves and its handlers."""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from plant_sim.vehicle import PlantVehicle

#: ``handler(msg, origin, wall)`` for one received message type.
MessageHandler = Callable[..., None]
#: ``handler(params, origin, wall) -> (MAV_RESULT, messages sent after the ACK)``.
CommandHandler = Callable[..., tuple[int, list]]


class Service:
    """One MAVLink microservice: reads and changes the state of ``vehicle``.

    ``messages`` maps message type names and ``commands`` MAV_CMD ids to the
    service's handlers; the vehicle dispatches to them.
    """

    def __init__(self, vehicle: PlantVehicle):
        self.vehicle = vehicle

    @property
    def messages(self) -> dict[str, MessageHandler]:
        return {}

    @property
    def commands(self) -> dict[int, CommandHandler]:
        return {}


def as_int(x: float) -> int | None:
    """A command parameter as an integer, or None if it is not one."""
    return int(x) if math.isfinite(x) and float(x).is_integer() else None
