"""The plant's single-threaded event loop: two UDP links, one vehicle, one clock.

``select()`` waits on both sockets with a timeout set by the next deadline (the
next real-time frame, at most 20 ms otherwise, for the wall-clock duties). Every
datagram is handled in arrival order, so a lockstep run is a deterministic
function of the messages the client sends.
"""
from __future__ import annotations

import gc
import json
import logging
import select
import signal
import sys
import time
from typing import TextIO

from mavguide.defaults import GCS_LINK_ID, OFFBOARD_LINK_ID
from mavguide.mavlink.signing import (
    NOTHING_UNSIGNED,
    READ_ONLY,
    SigningPolicy,
    StreamTable,
)
from plant_sim.clock import RealTimePacer
from plant_sim.config import PlantConfig
from plant_sim.links import UdpLink
from plant_sim.routing import Origin
from plant_sim.vehicle import LINKS, PlantVehicle

log = logging.getLogger("plant_sim")

IDLE_WAKE = 0.02  # s: the loop wakes at least this often for wall-clock duties
MAX_CATCH_UP = 50  # real-time frames flown per loop turn when behind (sockets stay served)


#: What each link still takes unsigned when the plant signs (docs/plant_sim.md): the ground
#: station its heartbeat and read-only requests; the offboard link nothing, since everything
#: the controller sends steers the vehicle.
UNSIGNED_POLICY = {"gcs": READ_ONLY, "offboard": NOTHING_UNSIGNED}
LINK_IDS = {"gcs": GCS_LINK_ID, "offboard": OFFBOARD_LINK_ID}


def link_policy(config: PlantConfig, name: str) -> SigningPolicy | None:
    if config.signing_key is None:
        return None
    return SigningPolicy(config.signing_key, UNSIGNED_POLICY[name], LINK_IDS[name])


class PlantApp:
    """Owns the links and the vehicle and runs them until stopped.

    Parameters
    ----------
    config : PlantConfig
    stdout : text stream
        Where the touchdown JSON line goes (nothing else is written there).
    """

    def __init__(self, config: PlantConfig, stdout: TextIO = sys.stdout):
        self.cfg = config
        self.stdout = stdout
        self.vehicle = PlantVehicle(config, on_touchdown=self._print_event, link_stats=self._link_stats)
        replays = StreamTable()  # one for the vehicle: a frame recorded on one link is a replay on the other
        targets = {"gcs": (config.gcs, config.gcs_local_port),
                   "offboard": (config.offboard, config.offboard_local_port)}
        self.links = {name: UdpLink(name, target, config.bind, local_port, config.sysid,
                                    signing=link_policy(config, name), replay_table=replays)
                      for name, (target, local_port) in targets.items() if target is not None}
        if config.signing_key is None:
            log.warning("links are unsigned: any process that reaches them can command the vehicle "
                        "(--signing-key FILE signs them)")
        self.pacer: RealTimePacer | None = None
        self.stop_reason: str | None = None
        self.exit_at: float | None = None

    def _link_stats(self) -> tuple[int, int]:
        counters = [link.counters for link in self.links.values()]
        return sum(c.malformed for c in counters), sum(c.unknown for c in counters)

    def _print_event(self, event: dict) -> None:
        self.stdout.write(json.dumps(event) + "\n")
        self.stdout.flush()
        log.info("touchdown: %s", json.dumps(event))

    def _flush(self) -> None:
        for out in self.vehicle.drain():
            for name in [out.link] if out.link else LINKS:
                if name in self.links:  # not a ground-station link the run has not got
                    self.links[name].send(out.msg, out.addr)
        for link in self.links.values():
            link.flush()

    def _read(self, ready, wall: float) -> None:
        for name, link in self.links.items():
            if link.sock not in ready:
                continue
            for msg, addr in link.receive():
                if name == "offboard" and self.vehicle.failure.link_down:
                    continue  # a mavlink_signal fault: the offboard link carries nothing
                origin = Origin(name, addr, (msg.get_srcSystem(), msg.get_srcComponent()))
                self.vehicle.handle(msg, origin, wall)
                self._flush()  # keep replies in order with the frames they cause

    def _real_time_frames(self, wall: float) -> None:
        assert self.pacer is not None  # real time only
        for _ in range(MAX_CATCH_UP):
            if self.pacer.due(self.vehicle.k + 1) > wall:
                return
            self.vehicle.tick(wall)
            self._flush()

    def _timeout(self, wall: float) -> float:
        wake = IDLE_WAKE
        if self.pacer is not None:
            wake = min(wake, self.pacer.due(self.vehicle.k + 1) - wall)
        return max(0.0, wake)

    def _check_exit(self, wall: float) -> None:
        event = self.vehicle.event
        if not self.cfg.exit_on_touchdown or event is None or not self.vehicle.at_rest:
            return
        if self.exit_at is None:
            self.exit_at = wall + self.cfg.exit_delay  # clients read the final frame meanwhile
        elif wall >= self.exit_at:
            self.stop_reason = event["event"]

    def _on_signal(self, signum, _frame) -> None:
        self.stop_reason = signal.Signals(signum).name

    def run(self) -> int:
        """Run until a signal, or touchdown with ``exit_on_touchdown``; the exit code.

        Raises :class:`~plant_sim.kernels.StartError` (links closed) when the initial state does not
        integrate: found by the kernels' load (:mod:`plant_sim.kernels`), which runs while the links
        are already served.
        """
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)
        self._log_start()
        wall = time.monotonic()
        if not self.cfg.lockstep:
            self.pacer = RealTimePacer(self.vehicle.grid, self.cfg.speedup, wall)
        self.vehicle.start(wall)
        self._flush()
        log.info("first frame sent; loading the kernels")
        self.vehicle.kernels.start()
        loading = True
        socks = [link.sock for link in self.links.values()]
        try:
            while self.stop_reason is None:
                if loading and self.vehicle.kernels.done:
                    self.vehicle.kernels.wait()  # StartError: the initial state does not integrate
                    loading = False
                    # The loaded stack and kernels are kept for good: the cyclic collector scans only
                    # what the flight allocates (a full collection of numba's objects stalls the loop
                    # for 40-90 ms, its younger generations for 2-8 ms). The garbage goes first: a
                    # warm pair's plant runs again in the same process.
                    gc.collect()
                    gc.freeze()
                ready, _, _ = select.select(socks, [], [], self._timeout(time.monotonic()))
                wall = time.monotonic()
                self._read(ready, wall)
                if self.pacer is not None:
                    self._real_time_frames(wall)
                self.vehicle.wall_tasks(wall)
                self._flush()
                self._check_exit(wall)
        finally:
            for link in self.links.values():
                link.close()
        log.info("stopped (%s); malformed datagrams: %d", self.stop_reason, self._link_stats()[0])
        return 1 if self.stop_reason == "lost" else 0

    def _log_start(self) -> None:
        c = self.cfg
        clock = "lockstep" if c.lockstep else f"real time x{c.speedup:g}"
        for name, link in self.links.items():
            log.info("%s link: local UDP port %d, sending to %s:%d", name, link.local_port, *link.target)
        log.info("sysid %d, instance %d, autopilot %s", c.sysid, c.instance, c.autopilot)
        log.info("r0=%s v0=%s wind=%s (%d switches) rate=%g Hz, %s",
                 list(c.r0), list(c.v0), c.wind_label, c.gusts.t.size, c.rate, clock)
