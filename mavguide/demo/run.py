"""``mavguide demo``: one full SITL landing on loopback, with telemetry, logs and plots.

Starts three processes — a Zenoh logger, plant_sim and the guidance node — wires
them on loopback (MAVLink over UDP on a free port; Zenoh with the embedded
loopback default, so any subscriber on the machine sees the telemetry, or
``--zenoh-isolated`` for a private network per run), shows live progress from
the Zenoh telemetry, and writes a run folder:

    logger files (telemetry.jsonl, one CSV per topic, <vehicle>.tlog, telemetry.mcap
    for Foxglove: ``foxglove-studio <run>/telemetry/telemetry.mcap``),
    touchdown.json (the plant's event), wind.json (the gust profile),
    summary.json, PNG plots, and each process's log.

Every process it started is stopped on exit, also on Ctrl-C or failure; the
exit code is non-zero if any part failed, and the message names the part and
its log. ``--runs N`` flies N landings with consecutive seeds and prints the
distribution of the touchdown errors.
"""
from __future__ import annotations

import importlib
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavguide import launcher
from mavguide.defaults import (
    GCS_PORT,
    PAPER_R0_HIGH,
    PAPER_R0_LOW,
    PAPER_V0_HIGH,
    PAPER_V0_LOW,
    VEHICLE_NAME,
    WIND_MODEL,
)
from mavguide.demo.progress import ProgressMonitor

PROG = "mavguide demo"
VEHICLE = VEHICLE_NAME
#: Seconds the logger may take to drain, export its files and exit (a few seconds of CPU for a landing,
#: much longer on a loaded machine).
LOGGER_STOP = 300.0


class PartFailed(Exception):
    """A process of the demo failed; the message names it and its log."""


@dataclass(frozen=True)
class DemoSettings:
    """One landing: initial state, gusts, clock, where to write."""

    run_dir: Path
    seed: int = 1
    wind: str = "any"
    wind_model: str = WIND_MODEL  # the plant's truth and the guidance's belief alike
    r0: tuple | None = None  # drawn from the seed in the paper's ranges when None
    v0: tuple | None = None
    lockstep: bool = True
    speedup: float = 1.0
    gcs: str = f"127.0.0.1:{GCS_PORT}"
    plots: bool = True
    timeout: float = 300.0  # s wall for the whole landing
    progress: bool = True
    zenoh_isolated: bool = False  # private per-run Zenoh configs instead of the loopback default


def initial_state(seed: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A random initial state inside the paper's ranges (docs/design.md section 3)."""
    rng = np.random.default_rng([seed, 424242])
    r0 = rng.uniform(PAPER_R0_LOW, PAPER_R0_HIGH).round(2)
    v0 = rng.uniform(PAPER_V0_LOW, PAPER_V0_HIGH).round(2)
    return tuple(r0.tolist()), tuple(v0.tolist())


class Processes:
    """The demo's child processes: started with logs in the run folder, always stopped."""

    def __init__(self, run_dir: Path):
        self.run_dir = run_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, args: list[str], stdout_file: str | None = None) -> subprocess.Popen:
        out = self.run_dir / stdout_file if stdout_file else subprocess.DEVNULL
        # Ctrl-C reaches the demo alone (it stops them in order); a demo killed takes them with it.
        proc = launcher.start([sys.executable, *args], stdout=out, stderr=self.log_path(name),
                              new_session=True, die_with_parent=True)
        self.procs[name] = proc
        return proc

    def log_path(self, name: str) -> Path:
        return self.run_dir / f"{name}.log"

    def wait(self, name: str, timeout: float) -> int:
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise PartFailed(f"{name} did not finish within {timeout:g} s (log: {self.log_path(name)})") from None

    def wait_for(self, name: str, timeout: float, watch: tuple = ()) -> int:
        """Wait for ``name`` to exit; fail at once if a watched process dies first."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            code = self.procs[name].poll()
            if code is not None:
                return code
            for other in watch:
                other_code = self.procs[other].poll()
                if other_code is not None and other_code != 0:
                    raise PartFailed(f"{other} exited with code {other_code} while the {name} was running "
                                     f"(log: {self.log_path(other)})")
            time.sleep(0.05)
        raise PartFailed(f"{name} did not finish within {timeout:g} s (log: {self.log_path(name)})")

    def interrupt(self, name: str) -> None:
        """SIGINT (a logger flushes, exports and prints its counts); :meth:`finish` waits for it."""
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)

    def finish(self, name: str, timeout: float = 10.0) -> int | None:
        """The exit code of an interrupted process, killed (PartFailed) if it hangs past ``timeout``."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise PartFailed(f"{name} hung on exit and was killed (log: {self.log_path(name)})") from None

    def stop_all(self) -> None:
        launcher.stop(*self.procs.values())


def fly(settings: DemoSettings) -> dict:
    """One landing end to end; returns the run summary (also written to summary.json)."""
    run = settings.run_dir.resolve()  # the children get absolute paths: they may run anywhere
    run.mkdir(parents=True, exist_ok=True)
    r0, v0 = (settings.r0, settings.v0) if settings.r0 is not None else initial_state(settings.seed)
    assert v0 is not None, "give both r0 and v0, or neither"
    mav_port = launcher.free_port(socket.SOCK_DGRAM)
    zenoh_cfg = _zenoh_configs(run) if settings.zenoh_isolated else None

    def zenoh_args(role: str) -> list[str]:
        return [] if zenoh_cfg is None else ["--zenoh-config", str(zenoh_cfg[role])]
    procs = Processes(run)
    monitor = None
    start = time.monotonic()
    try:
        # In lockstep the vehicle's clock runs ahead of the wall: the tlog follows it.
        clock = ["--tlog-clock", "vehicle"] if settings.lockstep else []
        procs.start("logger", ["-m", "mavguide", "log", "--key", f"mavguide/{VEHICLE}/**",
                               "--out", str(run / "telemetry"), *clock, *zenoh_args("logger")],
                    stdout_file="logger.out")
        plant_args = ["-m", "mavguide", "plant-sim", "--r0", *map(str, r0), "--v0", *map(str, v0),
                      "--wind", settings.wind, "--wind-model", settings.wind_model, "--seed", str(settings.seed),
                      "--write-wind", str(run / "wind.json"),
                      "--offboard", f"127.0.0.1:{mav_port}", "--gcs", settings.gcs, "--exit-on-touchdown"]
        plant_args += ["--lockstep"] if settings.lockstep else ["--speedup", str(settings.speedup)]
        procs.start("plant", plant_args, stdout_file="touchdown.json")
        if settings.progress:
            monitor = ProgressMonitor(None if zenoh_cfg is None else zenoh_cfg["monitor"], VEHICLE)
            monitor.start()
        procs.start("node", ["-m", "mavguide", "node", "--mavlink", f"udpin:127.0.0.1:{mav_port}", "--json",
                             "--vehicle", VEHICLE, "--expect-loggers", "1", "--wind-model", settings.wind_model,
                             *zenoh_args("node")],
                    stdout_file="node_summary.json")
        node_code = procs.wait_for("node", settings.timeout, watch=("plant", "logger"))
        if node_code != 0:
            raise PartFailed(f"node exited with code {node_code} (log: {procs.log_path('node')})")
        if monitor is not None:
            monitor.stop()
        # The node confirmed the logger has all it published: the logger's exports, the plant's exit
        # (half a second after the vehicle's rest) and the plots' imports run side by side from here.
        procs.interrupt("logger")
        if settings.plots:
            threading.Thread(target=importlib.import_module, args=("mavguide.demo.plots",), daemon=True).start()
        plant_code = procs.wait("plant", 15.0)
        if plant_code != 0:
            raise PartFailed(f"plant exited with code {plant_code} (log: {procs.log_path('plant')})")
        logger_code = procs.finish("logger", LOGGER_STOP)
        if logger_code not in (0, None):
            raise PartFailed(f"logger exited with code {logger_code} (log: {procs.log_path('logger')})")
    finally:
        # A second Ctrl-C must not cut the clean-up short.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            if monitor is not None:
                monitor.stop()
            procs.stop_all()
        finally:
            signal.signal(signal.SIGINT, previous)
    return _collect(settings, r0, v0, time.monotonic() - start)


def _zenoh_configs(run: Path) -> dict[str, Path]:
    """Zenoh config files of this run, one per role, no scouting (parallel demos and
    other sessions never meet). The logger and the progress monitor listen; the
    node connects to both (peers do not forward for each other)."""
    from mavguide.telemetry.network.config import isolated_config_dict

    ports = {role: launcher.free_port(socket.SOCK_STREAM) for role in ("logger", "monitor")}
    configs = {role: isolated_config_dict(port, listen=True, connect=False) for role, port in ports.items()}
    node = isolated_config_dict(ports["logger"], listen=False, connect=True)
    node["connect"]["endpoints"] = [f"tcp/127.0.0.1:{port}" for port in ports.values()]
    configs["node"] = node
    paths = {}
    for role, values in configs.items():
        paths[role] = run / f"zenoh-{role}.json5"
        paths[role].write_text(json.dumps(values, indent=2))
    return paths


def _read_json_line(path: Path, what: str) -> dict:
    try:
        lines = [line for line in path.read_text().splitlines() if line.strip()]
        return json.loads(lines[-1])
    except (OSError, IndexError, json.JSONDecodeError):
        raise PartFailed(f"no {what} in {path}") from None


def _collect(settings: DemoSettings, r0, v0, wall: float) -> dict:
    run = settings.run_dir
    touchdown = _read_json_line(run / "touchdown.json", "touchdown event")
    node = _read_json_line(run / "node_summary.json", "node summary")
    summary = {
        "seed": settings.seed, "wind": settings.wind, "wind_model": settings.wind_model, "lockstep": settings.lockstep,
        "r0": list(r0), "v0": list(v0), "touchdown": touchdown, "node": node,
        "messages_logged": _logger_counts(run), "plots": [], "wall_s": wall,
        "mcap": _mcap_path(run),
    }
    (run / "summary.json").write_text(json.dumps(summary, indent=2))  # before the plots, which may fail
    if settings.plots:
        try:
            from mavguide.demo.plots import plot_run

            summary["plots"] = [p.name for p in plot_run(run / "telemetry" / "telemetry.jsonl", VEHICLE, run)]
        except Exception as exc:  # plots are a view of the run: never lose the run for them
            print(f"{PROG}: no plots: {exc}", file=sys.stderr)
        (run / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _mcap_path(run: Path) -> str | None:
    """The run's MCAP file (every channel, for Foxglove), if the logger wrote one."""
    from mavguide.telemetry.record.raw import MCAP_NAME

    path = run / "telemetry" / MCAP_NAME
    return str(path) if path.exists() else None


def _logger_counts(run: Path) -> dict:
    """Messages logged per key, from the logger's exit report (its last JSON line)."""
    try:
        report = _read_json_line(run / "logger.out", "logger report")
    except PartFailed:
        return {}
    return report.get("counts", report)
