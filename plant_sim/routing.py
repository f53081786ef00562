"""Where a received message came from and where an outgoing one goes (no I/O)."""
from __future__ import annotations

from dataclasses import dataclass

from plant_sim.config import COMPID, SYSID, Address


@dataclass(frozen=True)
class Origin:
    """Where a message came from: link name, UDP address, MAVLink (sysid, compid)."""

    link: str
    addr: Address
    src: tuple[int, int]


@dataclass(frozen=True)
class Outgoing:
    """A message to send: ``link`` None = every link, ``addr`` None = every peer."""

    msg: object
    link: str | None = None
    addr: Address | None = None


def for_me(target_system: int, target_component: int | None = None, sysid: int = SYSID) -> bool:
    """Whether a message's target is vehicle ``sysid`` (0 = broadcast)."""
    if target_system not in (0, sysid):
        return False
    return target_component is None or target_component in (0, COMPID)
