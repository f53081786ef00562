"""One closed-loop SITL landing: a ``plant-sim`` process and a ``mavguide node`` process in lockstep.

They talk MAVLink over UDP on loopback, on ports free a moment before (each
landing its own), with the node's telemetry off, so that concurrent landings on
one machine never hear each other. Shared by ``mavguide campaign`` and
``tools/bench_sitl.py``.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavguide.defaults import WIND_MODEL
from plant_sim.harness import child_env, free_udp_port

__all__ = ["Flight", "fly"]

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
    wall_s: float  # the node process, start to exit
    node_stderr: str = ""
    plant_stderr: str = ""
    wind: dict[str, Any] | None = field(default=None)  # the gust profile the plant flew


def fly(r0: Sequence[float], v0: Sequence[float], workdir: Path, *, wind: str = "none", seed: int = 0,
        wind_model: str = WIND_MODEL, profile: str = "ideal", node_profile: str | None = None,
        vehicle_seed: int | None = None, node_args: Sequence[str] = (), telemetry: bool = False,
        timeout: float = 120.0) -> Flight:
    """Fly one lockstep landing from ``r0``, ``v0`` (ENU); files go to ``workdir``.

    ``profile`` is the plant's vehicle (a preset or a JSON file), ``node_profile``
    the one the node is told (default the same); ``seed`` seeds the gusts,
    ``vehicle_seed`` the sensor noise (default ``seed``). The node is killed after
    ``timeout`` wall seconds.
    """
    port, gcs = free_udp_port(), free_udp_port()
    wind_file = workdir / f"wind_{seed}.json"
    plant_cmd = [sys.executable, "-m", "mavguide", "plant-sim", "--lockstep", "--exit-on-touchdown",
                 "--r0", *map(repr, map(float, r0)), "--v0", *map(repr, map(float, v0)), "--wind", wind,
                 "--seed", str(seed), "--wind-model", wind_model, "--profile", profile,
                 "--write-wind", str(wind_file), "--offboard", f"127.0.0.1:{port}", "--gcs", f"127.0.0.1:{gcs}"]
    if vehicle_seed is not None:
        plant_cmd += ["--vehicle-seed", str(vehicle_seed)]
    node_cmd = [sys.executable, "-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{port}", "--json",
                "--quiet", "--wind-model", wind_model, "--profile", node_profile or profile]
    if not telemetry:
        node_cmd.append("--no-telemetry")
    node_cmd += list(node_args)
    env = child_env()
    plant_out_path, plant_err_path = workdir / "plant.out", workdir / "plant.err"
    with open(plant_out_path, "w") as plant_out, open(plant_err_path, "w") as plant_err:
        plant = subprocess.Popen(plant_cmd, stdout=plant_out, stderr=plant_err, env=env)
        try:
            start = time.monotonic()
            try:
                node = subprocess.run(node_cmd, capture_output=True, text=True, timeout=timeout, env=env)
                node_code, node_out, node_err = node.returncode, node.stdout, node.stderr
            except subprocess.TimeoutExpired as exc:
                node_code, node_out = None, _text(exc.stdout)
                node_err = _text(exc.stderr) + f"\nthe node ran longer than {timeout:g} s and was killed"
            wall = time.monotonic() - start
            # A node that stopped before touchdown leaves the plant waiting; after a touchdown the
            # plant has printed its line and would only idle out its exit delay.
            if node_code != 0 or plant_out_path.read_text().strip():
                plant.terminate()
            plant.wait(timeout=PLANT_EXIT_TIMEOUT)
        except subprocess.TimeoutExpired:
            pass
        finally:
            if plant.poll() is None:
                plant.kill()
                plant.wait()
    lines = plant_out_path.read_text().strip().splitlines()
    return Flight(touchdown=_last_json(lines, {"event": "none"}), summary=_last_json(node_out.strip().splitlines(), {}),
                  node_code=node_code, plant_code=plant.returncode, wall_s=wall,
                  node_stderr=node_err[-STDERR_TAIL:], plant_stderr=plant_err_path.read_text()[-STDERR_TAIL:],
                  wind=json.loads(wind_file.read_text()) if wind_file.exists() else None)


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
