"""One closed-loop SITL landing: a ``plant-sim`` process and a ``mavguide node`` process in lockstep.

They talk MAVLink over UDP on loopback, on ports free a moment before (each
landing its own), so that concurrent landings on one machine never hear each
other. The node's telemetry is off, or (``record``) published on a Zenoh network
private to the landing and logged by a ``mavguide log`` process of its own
(:mod:`~mavguide.campaign.recording`). :func:`fly` starts both processes afresh;
:mod:`~mavguide.campaign.warm` flies the same :class:`Landing` on processes kept
warm between landings. Shared by ``mavguide campaign`` and ``tools/bench_sitl.py``.
"""
from __future__ import annotations

import json
import resource
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavguide import launcher
from mavguide.campaign.recording import Recording
from mavguide.defaults import WIND_MODEL
from mavguide.launcher import child_env, free_udp_port, mavguide_command

__all__ = ["Flight", "Landing", "fly", "flight_of", "landing"]

#: Seconds the plant gets to print its touchdown line and exit once the node is done.
PLANT_EXIT_TIMEOUT = 10.0
#: Characters of a process's stderr kept for the messages.
STDERR_TAIL = 2000


@dataclass(frozen=True)
class Flight:
    """What the two processes of one landing said."""

    touchdown: dict[str, Any]  # the plant's last stdout line (``{"event": "none"}`` if it printed none)
    summary: dict[str, Any]  # the node's summary line (empty if it printed none)
    node_code: int | None  # None: killed at the timeout
    plant_code: int | None
    wall_s: float  # the node's run, start to exit
    node_stderr: str = ""
    plant_stderr: str = ""
    wind: dict[str, Any] | None = field(default=None)  # the gust profile the plant flew
    timings: dict[str, float] = field(default_factory=dict)  # where the wall time went (s)
    files: dict[str, bytes] = field(default_factory=dict)  # the telemetry log, by path in its folder


@dataclass(frozen=True)
class Landing:
    """The two command lines of one landing (``mavguide plant-sim ...``, ``mavguide node ...``), its files."""

    plant_argv: tuple[str, ...]
    node_argv: tuple[str, ...]
    workdir: Path
    wind_file: Path
    recording: Recording | None = None

    def out(self, part: str) -> Path:
        return self.workdir / f"{part}.out"

    def err(self, part: str) -> Path:
        return self.workdir / f"{part}.err"


def landing(r0: Sequence[float], v0: Sequence[float], workdir: Path, *, wind: str = "none", seed: int = 0,
            wind_model: str = WIND_MODEL, profile: str = "ideal", node_profile: str | None = None,
            vehicle_seed: int | None = None, node_args: Sequence[str] = (), plant_args: Sequence[str] = (),
            telemetry: bool = False,
            record: str | None = None) -> Landing:
    """The landing from ``r0``, ``v0`` (ENU) on fresh ports; files go to ``workdir``.

    ``profile`` is the plant's vehicle (a preset or a JSON file), ``node_profile``
    the one the node is told (default the same); ``seed`` seeds the gusts,
    ``vehicle_seed`` the sensor noise (default ``seed``); ``plant_args`` go to the plant as they
    are (``--faults FILE``). ``telemetry`` lets the node
    publish on the default Zenoh network; ``record`` (a vehicle name) logs its
    telemetry on a network of its own instead.
    """
    port = free_udp_port()
    wind_file = workdir / f"wind_{seed}.json"
    plant = ["--lockstep", "--exit-on-touchdown", "--r0", *map(repr, map(float, r0)),
             "--v0", *map(repr, map(float, v0)), "--wind", wind, "--seed", str(seed), "--wind-model", wind_model,
             "--profile", profile, "--write-wind", str(wind_file), "--offboard", f"127.0.0.1:{port}",
             "--no-gcs"]  # nobody watches a campaign's landing: no ground-station streams to pack and send
    if vehicle_seed is not None:
        plant += ["--vehicle-seed", str(vehicle_seed)]
    plant += list(plant_args)
    node = ["--mavlink", f"udpin:127.0.0.1:{port}", "--json", "--quiet", "--wind-model", wind_model,
            "--profile", node_profile or profile]
    recording = Recording.prepare(workdir, record) if record is not None else None
    if recording is not None:
        node += recording.node_args()
    elif not telemetry:
        node.append("--no-telemetry")
    return Landing(tuple(plant), tuple([*node, *node_args]), workdir, wind_file, recording)


def fly(r0: Sequence[float], v0: Sequence[float], workdir: Path, *, timeout: float = 120.0, **options) -> Flight:
    """Fly one lockstep landing (:func:`landing` takes ``options``) on two new processes.

    The node is killed after ``timeout`` wall seconds.
    """
    return fly_fresh(landing(r0, v0, workdir, **options), timeout)


def fly_fresh(spec: Landing, timeout: float) -> Flight:
    """``spec`` on a new plant process and a new node process."""
    timings: dict[str, float] = {}
    with _recorded(spec, timings):
        plant = launcher.start(mavguide_command("plant-sim", *spec.plant_argv), stdout=spec.out("plant"),
                               stderr=spec.err("plant"))
        try:
            start, cpu = time.monotonic(), _children_cpu()
            try:
                node = subprocess.run(mavguide_command("node", *spec.node_argv), capture_output=True, text=True,
                                      timeout=timeout, env=child_env())
                node_code, node_out, node_err = node.returncode, node.stdout, node.stderr
            except subprocess.TimeoutExpired as exc:
                node_code, node_out = None, _text(exc.stdout)
                node_err = _text(exc.stderr) + f"\nthe node ran longer than {timeout:g} s and was killed"
            wall = time.monotonic() - start
            now = _children_cpu()
            timings["node_cpu_s"], cpu = now - cpu, now
            spec.out("node").write_text(node_out)
            spec.err("node").write_text(node_err)
            # A node that stopped before touchdown leaves the plant waiting; after a touchdown the
            # plant has printed its line and would only idle out its exit delay.
            if node_code != 0 or spec.out("plant").read_text().strip():
                plant.terminate()
            plant.wait(timeout=PLANT_EXIT_TIMEOUT)
        except subprocess.TimeoutExpired:
            pass
        finally:
            if plant.poll() is None:
                plant.kill()
                plant.wait()
        timings["stop_s"] = time.monotonic() - start - wall
        timings["plant_cpu_s"] = _children_cpu() - cpu
    return flight_of(spec, node_code, plant.returncode, wall, timings)


class _recorded:
    """The landing's telemetry logger, if it records: started before, stopped after the flight."""

    def __init__(self, spec: Landing, timings: dict[str, float]):
        self.recording, self.timings = spec.recording, timings

    def __enter__(self):
        if self.recording is not None:
            self.recording.start()

    def __exit__(self, *exc):
        if self.recording is not None:
            start = time.monotonic()
            self.recording.stop()
            self.timings["log_stop_s"] = time.monotonic() - start


def flight_of(spec: Landing, node_code: int | None, plant_code: int | None, wall: float,
              timings: dict[str, float]) -> Flight:
    """The :class:`Flight` from the files the landing's processes left in its folder."""
    def read(path: Path) -> str:
        return path.read_text(errors="replace") if path.exists() else ""

    node_out, node_err = read(spec.out("node")), read(spec.err("node"))
    summary = _last_json(node_out.strip().splitlines(), {})
    if "wall_flight_s" in summary:
        flight = summary["wall_flight_s"]
        timings = {**timings, "flight_s": flight, "handshake_s": wall - flight}
        if "start_s" not in timings and summary.get("wall_start_s") is not None:  # a new node process
            start, handshake = summary["wall_start_s"], summary["wall_handshake_s"]
            timings.update(node_start_s=start, handshake_s=handshake, exit_s=wall - start - handshake - flight)
    files = spec.recording.files() if spec.recording is not None else {}
    return Flight(touchdown=_last_json(read(spec.out("plant")).strip().splitlines(), {"event": "none"}),
                  summary=summary, node_code=node_code, plant_code=plant_code, wall_s=wall,
                  node_stderr=node_err[-STDERR_TAIL:], plant_stderr=read(spec.err("plant"))[-STDERR_TAIL:],
                  wind=json.loads(spec.wind_file.read_text()) if spec.wind_file.exists() else None,
                  timings=timings, files=files)


def _children_cpu() -> float:
    """CPU seconds (user and system) of this process's ended and reaped children."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _text(data: bytes | str | None) -> str:
    if data is None:
        return ""
    return data.decode(errors="replace") if isinstance(data, bytes) else data


def _last_json(lines: list[str], default: dict) -> dict:
    try:
        value = json.loads(lines[-1]) if lines else default
    except json.JSONDecodeError:
        return default
    return value if isinstance(value, dict) else default
