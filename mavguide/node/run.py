"""One flight of the guidance node, start to verdict: find, enter offboard, fly, judge."""
from __future__ import annotations

import time
from collections.abc import Callable

from mavguide.guidance.algorithm1 import warm_up
from mavguide.node import flight, handshake
from mavguide.node.config import NodeConfig
from mavguide.node.node import GuidanceNode, open_link

__all__ = ["run_node"]


def run_node(config: NodeConfig, publisher=None, log=None, ready: Callable[[], None] | None = None) -> dict:
    """Connect, enter offboard, fly to touchdown; returns the summary.

    ``ready`` is called once the link is bound: a vehicle started after it is heard from
    its first heartbeat on (one started before may wait for its next, a second later).

    Raises
    ------
    NodeError
        The flight could not start or ended without a touchdown (its ``code`` is the exit code).
    """
    warm_up()  # the first plan must not cost a kernel load inside the loop
    node = GuidanceNode(config, open_link(config), publisher=publisher, log=log)
    try:
        if ready is not None:
            ready()
        handshake.find_vehicle(node)
        node.wait_for_state()
        node.first_plan()
        handshake.enter_offboard(node)
        node.event("offboard")
        start = time.monotonic()
        summary = flight.fly(node)
        return {**summary, "wall_flight_s": time.monotonic() - start}
    finally:
        node.close()
