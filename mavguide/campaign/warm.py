"""Landings on warm processes: a plant-sim process and a node process kept between a worker's runs.

A new process pays its interpreter, its imports and numba's cached kernels (about
a second each here) before it says a word; a landing of 300 m flies in about 1.3 s.
So each Dask worker keeps a pair: ``mavguide campaign --serve plant-sim`` and
``--serve node`` (:func:`mavguide.cli.campaign.serve`), which run the very
``main`` of ``mavguide plant-sim`` and ``mavguide node`` once per landing, with the
landing's flags, its output files, its own fresh ports and sockets. Each landing is
still a real plant process and a real node process talking MAVLink over UDP in
lockstep; nothing of one landing's state outlives it (the command builds it anew),
so a landing flies the same, bit for bit, on a warm pair as on new processes (a test
proves it).

The node is asked first and the plant only once the node's link is bound, so the
plant's first heartbeat is heard (a new pair of processes, started together, waits
for the plant's next one, a second later). After the node is done the plant's run
is ended with SIGTERM, as a one-shot plant is. A pair that misbehaves (a timeout,
a dead process, a run that raised) is killed and the next landing gets a new one.

:class:`PoolPlugin` is the Dask worker plugin that holds a worker's pool;
:func:`fly_on_worker` is the task.
"""
from __future__ import annotations

import functools
import json
import os
import select
import signal
import subprocess
import threading
import time
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from mavguide import launcher
from mavguide.campaign.dispersions import RunInputs
from mavguide.campaign.landing import PLANT_EXIT_TIMEOUT, Flight, Landing, flight_of, fly, landing
from mavguide.campaign.task import RUN_TIMEOUT, RunResult, fly_run
from mavguide.launcher import mavguide_command

__all__ = ["POOL_PLUGIN", "LandingPool", "PoolPlugin", "ServeError", "WarmPair", "fly_on_worker"]

POOL_PLUGIN = "mavguide-landing-pool"
#: Seconds a warm process may take to load its modules, and a node to bind its link.
START_TIMEOUT = 60.0


class ServeError(Exception):
    """A warm process that died or did not answer in time."""


class Server:
    """One warm process and its reply channel."""

    def __init__(self, command: str):
        self.command = command
        self.proc = launcher.start(mavguide_command("campaign", "--serve", command), stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, stderr=None)
        self._buffer = b""

    def wait_serving(self, timeout: float) -> None:
        self.reply(timeout, "serving")

    def request(self, argv: tuple[str, ...], stdout, stderr) -> None:
        assert self.proc.stdin is not None
        line = json.dumps({"argv": list(argv), "stdout": str(stdout), "stderr": str(stderr)}) + "\n"
        try:
            self.proc.stdin.write(line.encode())
            self.proc.stdin.flush()
        except OSError as exc:
            raise ServeError(f"the warm {self.command} process is gone ({exc})") from None

    def reply(self, timeout: float, *keys: str) -> dict[str, Any]:
        """The next reply holding one of ``keys``; ServeError at the timeout or the end of the process."""
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        while True:
            line, sep, rest = self._buffer.partition(b"\n")
            if sep:
                self._buffer = rest
                message = json.loads(line)
                if any(key in message for key in keys):
                    return message
                continue
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise ServeError(f"the warm {self.command} process did not answer within {timeout:g} s")
            chunk = os.read(fd, 65536)
            if not chunk:
                raise ServeError(f"the warm {self.command} process ended (exit code {self.proc.wait()})")
            self._buffer += chunk

    def signal(self, signum: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signum)

    def close(self, timeout: float = 5.0) -> None:
        """End of stdin ends the process; a process that does not end is killed."""
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
            self.proc.wait(timeout)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


class WarmPair:
    """A warm plant process and a warm node process, flying one landing at a time."""

    def __init__(self):
        start = time.monotonic()
        self.plant, self.node = Server("plant-sim"), Server("node")
        self.healthy = True
        try:
            self.plant.wait_serving(START_TIMEOUT)
            self.node.wait_serving(START_TIMEOUT)
        except ServeError:
            self.close()
            raise
        self.start_s = time.monotonic() - start  # the processes' start: once per pair
        self.landings = 0
        self.compiled = 0  # kernels its processes compiled rather than loaded from numba's cache

    def fly(self, spec: Landing, timeout: float) -> Flight:
        """Fly ``spec``; a pair that misbehaved is left unhealthy (the caller drops it)."""
        timings = {"start_s": self.start_s if self.landings == 0 else 0.0}
        self.landings += 1
        if spec.recording is not None:
            spec.recording.start()
        start = time.monotonic()
        node_code = plant_code = None
        try:
            self.node.request(spec.node_argv, spec.out("node"), spec.err("node"))
            ready = self.node.reply(timeout, "ready", "exit")
            timings["node_ready_s"] = time.monotonic() - start
            plant_asked = "ready" in ready
            if plant_asked:
                self.plant.request(spec.plant_argv, spec.out("plant"), spec.err("plant"))
                ready = self.node.reply(timeout, "exit")
            node_code = ready["exit"]
            self.compiled = max(self.compiled, ready.get("compiled", 0))
            wall = time.monotonic() - start
            if plant_asked:
                plant_code = self._stop_plant(spec, node_code)
        except ServeError as exc:
            self.healthy = False
            wall = time.monotonic() - start
            with spec.err("node" if node_code is None else "plant").open("a") as err:
                err.write(f"\n{exc}; killed\n")
        finally:
            if spec.recording is not None:
                log_start = time.monotonic()
                spec.recording.stop()
                timings["log_stop_s"] = time.monotonic() - log_start
        timings["stop_s"] = time.monotonic() - start - wall
        return flight_of(spec, node_code, plant_code, wall, timings)

    def _stop_plant(self, spec: Landing, node_code: int) -> int | None:
        """End the plant's run (its touchdown line is printed, or the node gave up); its exit code."""
        if node_code != 0 or spec.out("plant").read_text().strip():
            self.plant.signal(signal.SIGTERM)
        answer = self.plant.reply(PLANT_EXIT_TIMEOUT, "exit")
        self.compiled = max(self.compiled, answer.get("compiled", 0))
        return answer["exit"]

    def close(self) -> None:
        for server in (self.node, self.plant):
            if not self.healthy:
                server.signal(signal.SIGKILL)
            server.close()


class LandingPool:
    """A worker's warm pairs: one per landing flown at once (one per worker thread)."""

    def __init__(self):
        self._idle: list[WarmPair] = []
        self._lock = threading.Lock()

    def warm_up(self, inputs: RunInputs) -> None:
        """Start a pair now and fly ``inputs`` on it, so the first landing pays neither.

        A kernel compiled in a process and one loaded from numba's cache differ in the
        last bits, and a replay's new processes load the cache. So a pair that compiled
        anything (the cache was cold or stale; it is written now) is replaced by a new
        one, which loads what the first wrote.
        """
        pair = WarmPair()
        fly_run(inputs, fly=functools.partial(_fly_on, pair))
        if not pair.healthy or pair.compiled:
            pair.close()
            pair = WarmPair()
        pair.landings = 1  # its start is the warm-up's, not a landing's
        with self._lock:
            self._idle.append(pair)

    def fly(self, r0, v0, workdir, *, timeout: float = RUN_TIMEOUT, **options) -> Flight:
        """:func:`mavguide.campaign.landing.fly` on a warm pair."""
        with self._lock:
            pair = self._idle.pop() if self._idle else None
        if pair is None:
            try:
                pair = WarmPair()
            except (ServeError, OSError):  # no warm process: the landing on new ones
                return fly(r0, v0, workdir, timeout=timeout, **options)
        try:
            return pair.fly(landing(r0, v0, workdir, **options), timeout)
        finally:
            if pair.healthy:
                with self._lock:
                    self._idle.append(pair)
            else:
                pair.close()

    def close(self) -> None:
        with self._lock:
            pairs, self._idle = self._idle, []
        for pair in pairs:
            pair.close()


def _fly_on(pair: WarmPair, r0, v0, workdir, *, timeout: float = RUN_TIMEOUT, **options) -> Flight:
    return pair.fly(landing(r0, v0, workdir, **options), timeout)


class PoolPlugin(WorkerPlugin):
    """The Dask worker plugin holding the worker's :class:`LandingPool` (closed with the worker)."""

    name = POOL_PLUGIN

    def setup(self, worker) -> None:
        self.pool = LandingPool()

    def teardown(self, worker) -> None:
        self.pool.close()


def worker_pool(worker=None) -> LandingPool | None:
    """The pool of this Dask worker (None outside a worker, or without the plugin)."""
    if worker is None:
        from distributed import get_worker

        try:
            worker = get_worker()
        except ValueError:
            return None
    plugin = worker.plugins.get(POOL_PLUGIN)
    return plugin.pool if isinstance(plugin, PoolPlugin) else None


def fly_on_worker(inputs: RunInputs, timeout: float = RUN_TIMEOUT, record: bool = False) -> RunResult:
    """The campaign's task: :func:`~mavguide.campaign.task.fly_run` on the worker's warm pair."""
    pool = worker_pool()
    return fly_run(inputs, timeout, record=record, fly=pool.fly if pool is not None else fly)
