"""``mavguide demo``: one full SITL landing on loopback, with telemetry, logs and plots.

The landing itself is :func:`mavguide.demo.run.fly`; this module is its command
line: flags, run folders under ``--out`` (relative to the current folder), the
table printed at the end and, with ``--runs N``, the distribution of the errors.
"""
from __future__ import annotations

import signal
import statistics
import sys
import time
from pathlib import Path

from mavguide.cli.common import ArgumentParser, add_wind_model_argument, fail, float_range, int_range, seed_type
from mavguide.defaults import GCS_PORT

PROG = "mavguide demo"
#: Most landings one command flies (each takes a few seconds in lockstep).
MAX_RUNS = 10_000


def print_table(summary: dict) -> None:
    td, node = summary["touchdown"], summary["node"]
    rows = [
        ("touchdown eps_r", f"{td['eps_r']:.3e} m"), ("touchdown eps_v", f"{td['eps_v']:.3e} m/s"),
        ("touchdown time", f"{td['t']:.3f} s"), ("energy 1/2 int|a_c|^2", f"{node['energy']:.3f} m^2/s^3"),
        ("plans made", str(node["plans"])),
        ("plan compute median / max",
         f"{node['plan_compute_median_s'] * 1e3:.2f} / {node['plan_compute_max_s'] * 1e3:.2f} ms"),
        ("setpoints sent", str(node["setpoints_sent"])), ("wall time", f"{summary['wall_s']:.2f} s"),
    ]
    for key, count in sorted(summary["messages_logged"].items()):
        rows.append((f"logged {key}", str(count)))
    if summary.get("mcap"):
        rows.append(("mcap (open in Foxglove)", summary["mcap"]))
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="One full SITL landing on loopback: plant, guidance, telemetry, plots.")
    p.add_argument("--out", type=Path, default=Path("runs"), help="parent folder of the run folders (default runs/)")
    p.add_argument("--seed", type=seed_type, default=1, help="seed of the gusts and of the initial state (default 1)")
    p.add_argument("--wind", choices=("none", "uni", "any"), default="any", help="gust scenario (default any)")
    add_wind_model_argument(p, "how the gusts enter the drag, for the plant and the guidance alike")
    p.add_argument("--r0", nargs=3, type=float_range(-1e6, 1e6), metavar=("X", "Y", "Z"),
                   help="initial position ENU (m)")
    p.add_argument("--v0", nargs=3, type=float_range(-1e4, 1e4), metavar=("VX", "VY", "VZ"),
                   help="initial velocity ENU (m/s)")
    p.add_argument("--realtime", action="store_true", help="real time instead of lockstep (to watch it in a GCS)")
    p.add_argument("--speedup", type=float_range(0.0, 1000.0, open_low=True), default=1.0,
                   help="real-time speed-up (default 1)")
    p.add_argument("--gcs", default=f"127.0.0.1:{GCS_PORT}",
                   help="where the plant sends its GCS link (default %(default)s)")
    p.add_argument("--runs", type=int_range(1, MAX_RUNS), default=1, help="fly N landings with seeds SEED..SEED+N-1")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--timeout", type=float_range(0.0, 86400.0, open_low=True), default=300.0,
                   help="wall seconds allowed per landing")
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
    raise FileExistsError(f"cannot make a new run folder in {parent}")


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from mavguide.demo.run import DemoSettings, PartFailed, fly

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _interrupt)
    if (args.r0 is None) != (args.v0 is None):
        return fail(PROG, "give both --r0 and --v0, or neither")
    if args.r0 is not None and args.r0[2] <= 0:
        return fail(PROG, "--r0: the altitude must be positive")
    summaries = []
    for k in range(args.runs):
        seed = args.seed + k
        try:
            run_dir = _run_dir(args.out, seed)
        except OSError as exc:
            return fail(PROG, f"--out {args.out}: {exc}")
        settings = DemoSettings(
            run_dir=run_dir, seed=seed, wind=args.wind, wind_model=args.wind_model,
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

