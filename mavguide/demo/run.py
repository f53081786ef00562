"""``mavguide demo``: one full SITL landing on loopback, with telemetry, logs and plots.

Starts three processes — a Zenoh logger, plant_sim and the guidance node — wires
them on loopback (MAVLink over UDP on a free port; Zenoh with the embedded
loopback default, so any subscriber on the machine sees the telemetry, or
``--zenoh-isolated`` for a private network per run), shows live progress from
the Zenoh telemetry, and writes a run folder:

    logger files (telemetry.jsonl, one CSV per topic, <vehicle>.tlog),
    touchdown.json (the plant's event), wind.json (the gust profile),
    summary.json, PNG plots, and each process's log.

Every process it started is stopped on exit, also on Ctrl-C or failure; the
exit code is non-zero if any part failed, and the message names the part and
its log. ``--runs N`` flies N landings with consecutive seeds and prints the
distribution of the touchdown errors.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavguide.cli.common import ArgumentParser, fail, finite_float, seed_type

PROG = "mavguide demo"
ROOT = Path(__file__).resolve().parents[2]
VEHICLE = "rocket1"


class PartFailed(Exception):
    """A process of the demo failed; the message names it and its log."""


@dataclass(frozen=True)
class DemoSettings:
    """One landing: initial state, gusts, clock, where to write."""

    run_dir: Path
    seed: int = 1
    wind: str = "any"
    r0: tuple | None = None  # drawn from the seed in the paper's ranges when None
    v0: tuple | None = None
    lockstep: bool = True
    speedup: float = 1.0
    gcs: str = "127.0.0.1:14550"
    plots: bool = True
    timeout: float = 300.0  # s wall for the whole landing
    progress: bool = True
    zenoh_isolated: bool = False  # private per-run Zenoh configs instead of the loopback default


def initial_state(seed: int):
    """A random initial state inside the paper's ranges (DESIGN.md section 3)."""
    rng = np.random.default_rng([seed, 424242])
    r0 = rng.uniform([-1000, -1000, 8000], [1000, 1000, 10000]).round(2)
    v0 = rng.uniform([-100, -100, -500], [100, 100, -300]).round(2)
    return tuple(r0.tolist()), tuple(v0.tolist())


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _child_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Processes:
    """The demo's child processes: started with logs in the run folder, always stopped."""

    def __init__(self, run_dir: Path):
        self.run_dir = run_dir
        self.procs: dict[str, subprocess.Popen] = {}
        self._files = []

    def start(self, name: str, args: list[str], stdout_file: str | None = None) -> subprocess.Popen:
        log = open(self.run_dir / f"{name}.log", "w")
        out = open(self.run_dir / stdout_file, "w") if stdout_file else subprocess.DEVNULL
        self._files += [log] + ([out] if stdout_file else [])
        proc = subprocess.Popen([sys.executable, *args], stdout=out, stderr=log, env=_child_env(), cwd=ROOT,
                                start_new_session=True)  # Ctrl-C reaches the demo alone; it stops them in order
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

    def interrupt(self, name: str, timeout: float = 10.0) -> int | None:
        """SIGINT (a logger flushes and prints its counts), then SIGKILL if it hangs."""
        proc = self.procs.get(name)
        if proc is None or proc.poll() is not None:
            return None if proc is None else proc.returncode
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise PartFailed(f"{name} hung on exit and was killed (log: {self.log_path(name)})") from None

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + 5.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for f in self._files:
            f.close()


def fly(settings: DemoSettings) -> dict:
    """One landing end to end; returns the run summary (also written to summary.json)."""
    run = settings.run_dir
    run.mkdir(parents=True, exist_ok=True)
    r0, v0 = (settings.r0, settings.v0) if settings.r0 is not None else initial_state(settings.seed)
    mav_port = _free_port(socket.SOCK_DGRAM)
    zenoh_cfg = _zenoh_configs(run) if settings.zenoh_isolated else None

    def zenoh_args(role: str) -> list[str]:
        return [] if zenoh_cfg is None else ["--zenoh-config", str(zenoh_cfg[role])]
    procs = Processes(run)
    monitor = None
    start = time.monotonic()
    try:
        procs.start("logger", ["-m", "mavguide", "log", "--key", f"mavguide/{VEHICLE}/**",
                               "--out", str(run / "telemetry"), *zenoh_args("logger")],
                    stdout_file="logger.out")
        plant_args = ["-m", "mavguide", "plant-sim", "--r0", *map(str, r0), "--v0", *map(str, v0),
                      "--wind", settings.wind, "--seed", str(settings.seed), "--write-wind", str(run / "wind.json"),
                      "--offboard", f"127.0.0.1:{mav_port}", "--gcs", settings.gcs, "--exit-on-touchdown"]
        plant_args += ["--lockstep"] if settings.lockstep else ["--speedup", str(settings.speedup)]
        procs.start("plant", plant_args, stdout_file="touchdown.json")
        if settings.progress:
            monitor = ProgressMonitor(None if zenoh_cfg is None else zenoh_cfg["monitor"], VEHICLE)
            monitor.start()
        procs.start("node", ["-m", "mavguide", "node", "--connect", f"udpin:127.0.0.1:{mav_port}", "--json",
                             "--vehicle", VEHICLE, "--expect-loggers", "1", *zenoh_args("node")],
                    stdout_file="node_summary.json")
        node_code = procs.wait_for("node", settings.timeout, watch=("plant", "logger"))
        if node_code != 0:
            raise PartFailed(f"node exited with code {node_code} (log: {procs.log_path('node')})")
        plant_code = procs.wait("plant", 15.0)
        if plant_code != 0:
            raise PartFailed(f"plant exited with code {plant_code} (log: {procs.log_path('plant')})")
        if monitor is not None:
            monitor.stop()
        logger_code = procs.interrupt("logger")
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
    from mavguide.telemetry.config import isolated_config_dict

    ports = {role: _free_port(socket.SOCK_STREAM) for role in ("logger", "monitor")}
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
        "seed": settings.seed, "wind": settings.wind, "lockstep": settings.lockstep,
        "r0": list(r0), "v0": list(v0), "touchdown": touchdown, "node": node,
        "messages_logged": _logger_counts(run), "plots": [], "wall_s": wall,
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


def _logger_counts(run: Path) -> dict:
    """Messages logged per key, from the logger's exit report (its last JSON line)."""
    try:
        report = _read_json_line(run / "logger.out", "logger report")
    except PartFailed:
        return {}
    return report.get("counts", report)


class ProgressMonitor:
    """Live progress from the Zenoh telemetry: one status line on stderr."""

    def __init__(self, zenoh_config: Path | None, vehicle: str):
        self.zenoh_config = zenoh_config
        self.vehicle = vehicle
        self._state = {}
        self._plan = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            self._thread.join(timeout=5.0)
            print(file=sys.stderr)

    def _run(self) -> None:
        from mavguide.telemetry.config import ZenohSettings, build_config, open_session

        try:
            file = None if self.zenoh_config is None else str(self.zenoh_config)
            with open_session(build_config(ZenohSettings(config_file=file))) as session:
                for topic in ("state", "plan"):
                    session.declare_subscriber(f"mavguide/{self.vehicle}/{topic}", self._on(topic))
                while not self._stop.wait(0.25):
                    self._print()
        except Exception as exc:  # progress is a nicety: never fail the landing for it
            print(f"\n{PROG}: no live progress ({exc})", file=sys.stderr)

    def _on(self, topic: str):
        def handler(sample) -> None:
            try:
                data = json.loads(bytes(sample.payload.to_bytes()))
            except (ValueError, AttributeError):
                return
            (self._state if topic == "state" else self._plan).update(data)
        return handler

    def _print(self) -> None:
        s, p = self._state, self._plan
        if not s.get("pos_enu") or p.get("t") is None or p.get("scenario_t") is None:
            return
        r, v = np.array(s["pos_enu"]), np.array(s["vel_enu"])
        since_plan = (s.get("t") or 0.0) - p["t"]  # both on the vehicle's clock
        t = p["scenario_t"] + since_plan
        tgo = p.get("time_to_go", float("nan")) - since_plan
        line = (f"\rt={t:6.2f} s  alt={r[2]:8.1f} m  speed={np.linalg.norm(v):6.1f} m/s  "
                f"tgo={tgo:6.2f} s  plan={1e3 * p.get('compute_s', float('nan')):5.2f} ms  ")
        print(line, end="", file=sys.stderr, flush=True)


def print_table(summary: dict) -> None:
    td, node = summary["touchdown"], summary["node"]
    rows = [
        ("touchdown eps_r", f"{td['eps_r']:.3e} m"), ("touchdown eps_v", f"{td['eps_v']:.3e} m/s"),
        ("touchdown time", f"{td['t']:.3f} s"), ("energy 1/2 int|a_c|^2", f"{node['energy']:.3f} m^2/s^3"),
        ("plans made", str(node["plans"])),
        ("plan compute median / max", f"{node['plan_compute_median_s'] * 1e3:.2f} / {node['plan_compute_max_s'] * 1e3:.2f} ms"),
        ("setpoints sent", str(node["setpoints_sent"])), ("wall time", f"{summary['wall_s']:.2f} s"),
    ]
    for key, count in sorted(summary["messages_logged"].items()):
        rows.append((f"logged {key}", str(count)))
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="One full SITL landing on loopback: plant, guidance, telemetry, plots.")
    p.add_argument("--out", type=Path, default=Path("runs"), help="parent folder of the run folders (default runs/)")
    p.add_argument("--seed", type=seed_type, default=1, help="seed of the gusts and of the initial state (default 1)")
    p.add_argument("--wind", choices=("none", "uni", "any"), default="any", help="gust scenario (default any)")
    p.add_argument("--r0", nargs=3, type=finite_float, metavar=("X", "Y", "Z"), help="initial position ENU (m)")
    p.add_argument("--v0", nargs=3, type=finite_float, metavar=("VX", "VY", "VZ"), help="initial velocity ENU (m/s)")
    p.add_argument("--realtime", action="store_true", help="real time instead of lockstep (to watch it in a GCS)")
    p.add_argument("--speedup", type=finite_float, default=1.0, help="real-time speed-up (default 1)")
    p.add_argument("--gcs", default="127.0.0.1:14550", help="where the plant sends its GCS link (default %(default)s)")
    p.add_argument("--runs", type=int, default=1, help="fly N landings with seeds SEED..SEED+N-1")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--timeout", type=finite_float, default=300.0, help="wall seconds allowed per landing")
    p.add_argument("--zenoh-isolated", action="store_true",
                   help="private Zenoh network for this run (default: the loopback default, so any "
                        "subscriber on this machine sees the telemetry)")
    return p


def _interrupt(signum, _frame):
    """SIGTERM and SIGHUP end the demo like Ctrl-C: every process stopped."""
    raise KeyboardInterrupt


def _run_dir(parent: Path, seed: int) -> Path:
    """A new run folder: ``<time>-seed<S>``, with a suffix if that exists already."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for n in range(1000):
        path = parent / f"{stamp}-seed{seed}{'' if n == 0 else f'-{n}'}"
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            continue
    raise PartFailed(f"cannot make a new run folder in {parent}")


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _interrupt)
    if (args.r0 is None) != (args.v0 is None):
        return fail(PROG, "give both --r0 and --v0, or neither")
    if args.r0 is not None and args.r0[2] <= 0:
        return fail(PROG, "--r0: the altitude must be positive")
    if args.runs < 1 or args.speedup <= 0 or args.timeout <= 0:
        return fail(PROG, "--runs, --speedup and --timeout must be positive")
    summaries = []
    for k in range(args.runs):
        seed = args.seed + k
        try:
            run_dir = _run_dir(args.out, seed)
        except (PartFailed, OSError) as exc:
            return fail(PROG, f"--out {args.out}: {exc}")
        settings = DemoSettings(
            run_dir=run_dir, seed=seed, wind=args.wind,
            r0=tuple(args.r0) if args.r0 else None, v0=tuple(args.v0) if args.v0 else None,
            lockstep=not args.realtime, speedup=args.speedup, gcs=args.gcs,
            plots=not args.no_plots, timeout=args.timeout, progress=sys.stderr.isatty(),
            zenoh_isolated=args.zenoh_isolated)
        print(f"{PROG}: landing {k + 1}/{args.runs}, seed {seed}, wind {args.wind}, "
              f"{'real time' if args.realtime else 'lockstep'} -> {settings.run_dir}", file=sys.stderr)
        try:
            summary = fly(settings)
        except PartFailed as exc:
            return fail(PROG, str(exc), code=1)
        except KeyboardInterrupt:
            print(f"\n{PROG}: interrupted; every process stopped (run folder: {settings.run_dir})", file=sys.stderr)
            return 130
        summaries.append(summary)
        print_table(summary)
        print(f"run folder: {settings.run_dir}")
    if args.runs > 1:
        _print_distribution(summaries, args.out / f"{time.strftime('%Y%m%d-%H%M%S')}-distribution.png")
    return 0


def _print_distribution(summaries: list[dict], png: Path) -> None:
    eps_r = [s["touchdown"]["eps_r"] for s in summaries]
    eps_v = [s["touchdown"]["eps_v"] for s in summaries]
    print(f"\n{len(summaries)} landings:")
    for name, values, unit in (("eps_r", eps_r, "m"), ("eps_v", eps_v, "m/s")):
        print(f"  {name}: mean {statistics.mean(values):.3e}  median {statistics.median(values):.3e}  "
              f"max {max(values):.3e} {unit}")
    try:
        from mavguide.demo.plots import plot_distribution

        print(f"  histogram: {plot_distribution(eps_r, eps_v, png)}")
    except ImportError:
        pass

