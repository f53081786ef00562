"""Benchmark: the wall time of every command's ``--help``, as a user waits for it.

Each command runs as a new process (``python -m mavguide CMD --help``, and the ``plant-sim`` entry
point) ``--runs`` times, interleaved with a baseline process that starts the interpreter and imports
argparse. It prints the median and the worst run of each, the median less the baseline's (what the
command itself costs), and the heavy modules its help imports.

    python tools/bench_help.py --runs 7
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavguide.cli.main import SUBCOMMANDS  # noqa: E402

#: Modules worth naming when a help loads them (each costs tens of milliseconds or more).
HEAVY = ("numpy", "scipy", "numba", "pymavlink.dialects.v20.common", "zenoh", "foxglove", "distributed")
BASELINE = [sys.executable, "-c", "import argparse"]
PROBE = ("import runpy, sys; sys.argv = ['mavguide', {command!r}, '--help']\n"
         "try:\n    runpy.run_module('mavguide', run_name='__main__')\nexcept SystemExit:\n    pass\n"
         "print(' '.join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)")


def _wall(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False, cwd=ROOT)
    return time.perf_counter() - start


def _heavy(command: str) -> str:
    out = subprocess.run([sys.executable, "-c", PROBE.format(command=command, heavy=HEAVY)], capture_output=True,
                         text=True, check=False, cwd=ROOT)
    return out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="runs of each command (default: 7)")
    parser.add_argument("--limit", type=float, default=0.3, help="the target, s (default: 0.3)")
    args = parser.parse_args()
    commands = {name: [sys.executable, "-m", "mavguide", name, "--help"] for name in sorted(SUBCOMMANDS)}
    commands["plant-sim (entry point)"] = [str(Path(sys.executable).parent / "plant-sim"), "--help"]
    times: dict[str, list[float]] = {name: [] for name in ["baseline", *commands]}
    for _ in range(args.runs):
        for name, argv in commands.items():
            times["baseline"].append(_wall(BASELINE))
            times[name].append(_wall(argv))
    base = statistics.median(times["baseline"])
    print(f"{'command':<26} {'median s':>9} {'worst s':>8} {'- baseline':>10}  heavy imports")
    for name, runs in times.items():
        median = statistics.median(runs)
        heavy = "" if name == "baseline" or name.startswith("plant-sim (") else _heavy(name)
        mark = "" if median <= args.limit else f"  > {args.limit:g} s"
        print(f"{name:<26} {median:9.3f} {max(runs):8.3f} {median - base:10.3f}  {heavy}{mark}")
    slow = [name for name, runs in times.items() if statistics.median(runs) > args.limit]
    print(f"{len(commands) - len(slow)} of {len(commands)} commands within {args.limit:g} s (median of {args.runs})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
