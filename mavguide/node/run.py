"""One flight of the guidance node, start to verdict: find, enter offboard, fly, judge."""
from __future__ import annotations

import gc
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path

from mavguide.guidance.closed_loop import background, filter_steps
from mavguide.guidance.planning.algorithm1 import warm_up
from mavguide.model.physics import physics_params
from mavguide.node import flight, handshake, standard
from mavguide.node.config import NodeConfig
from mavguide.node.link import open_link
from mavguide.node.node import GuidanceNode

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
    link = open_link(config)
    bound, started = time.monotonic(), _process_age()
    kernels = _load_kernels()
    node = GuidanceNode(config, link, publisher=publisher, log=log)
    passed: frozenset = frozenset()
    try:
        if ready is not None:
            ready()
        while True:
            try:
                _enter_flight(node, passed, kernels)
                break
            except handshake.Stalled as stalled:  # not a vehicle to fly: pin another
                node.log(f"{stalled}: looking for another vehicle")
                passed |= {stalled.key}
                link.pinned = None
                node = GuidanceNode(config, link, publisher=publisher, log=log)
        # What is loaded by now (the stack, numba's kernels) is kept for good: the cyclic collector
        # scans only what the flight allocates. A full collection of numba's objects stalls the
        # loop for 40-90 ms, its younger generations for 2-8 ms. The garbage goes first, so a
        # process that flies again (a campaign's warm pair) does not keep an earlier flight's cycles.
        gc.collect()
        gc.freeze()
        start = time.monotonic()
        summary = flight.fly(node)
        return {**summary, "wall_start_s": started, "wall_handshake_s": start - bound,
                "wall_flight_s": time.monotonic() - start}
    finally:
        node.close()


def _load_kernels() -> Future:
    """Load the planning kernels and the state estimator's on a thread of their own while the handshake
    waits on the link; the future's result (None, or what the load raised) is awaited before the first
    plan. A kernel first met in flight stalls the loop while numba loads it (1.3 s on a new process)."""
    loaded: Future = Future()

    def load() -> None:
        try:
            warm_up()
            filter_steps.warm_up(physics_params())  # the state estimator's, met at the first measurement
        except BaseException as exc:  # re-raised where the flight waits for the kernels
            loaded.set_exception(exc)
        else:
            loaded.set_result(None)

    threading.Thread(target=load, name="kernel-load", daemon=True).start()
    return loaded


def _enter_flight(node: GuidanceNode, passed: frozenset, kernels: Future) -> None:
    """Pin the vehicle, plan, and enter offboard (a standard multicopter: climb to the start first)."""
    handshake.find_vehicle(node, passed)
    if node.multicopter:
        node.wait_for_state(on_ground_ok=True)
        kernels.result()  # on the ground, before the climb: no setpoint stream to keep up meanwhile
        background.warm_up()  # the bounded search's kernels too: it runs in a worker thread in flight
        standard.take_off(node)
        node.first_plan()
        return
    node.wait_for_state()
    kernels.result()  # the first plan must not pay for the kernels' load in the loop
    node.first_plan()
    stream = max(node.cfg.stream_before_offboard, standard.STANDARD_STREAM) if node.standard else None
    handshake.enter_offboard(node, stream=stream)
    node.event("offboard")


def _process_age() -> float | None:
    """Seconds since this process started (Linux ``/proc/self/stat``, 10 ms ticks); None where unknown."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        return time.clock_gettime(time.CLOCK_BOOTTIME) - int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None
