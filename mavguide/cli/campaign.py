"""``mavguide campaign``: the command line of :func:`mavguide.campaign.run_campaign` and ``rerun``.

Every flag and the dispersions file are checked before anything is written; bad
input gives a one-line ``mavguide campaign: error: ...`` and exit code 2.
Exit codes: 0 every run landed (or every replay repeated its row), 1 some did
not, 2 bad input, 130 interrupted (the finished rows are saved).

``mavguide campaign --serve plant-sim|node`` is a worker's warm process
(:mod:`mavguide.campaign.warm`): it runs that command once per request, see :func:`serve`.
"""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import signal
import sys
import traceback
from pathlib import Path

from mavguide.cli.cluster import add_scheduler_arguments, check_scheduler_arguments
from mavguide.cli.common import ArgumentParser, UsageError, fail, float_range, int_range, read_json_file, seed_type

PROG = "mavguide campaign"
MAX_RUNS = 10_000_000
MAX_WORKERS = 256


def run_list(text: str) -> tuple[int, ...]:
    """argparse type: comma-separated run numbers, sorted, without repeats."""
    try:
        values = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated run numbers (got {text!r})") from None
    if not values or values[0] < 0:
        raise argparse.ArgumentTypeError(f"expected run numbers >= 0 (got {text!r})")
    return tuple(values)


def folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder name")
    return Path(text)


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Closed-loop SITL landings (plant-sim + node in lockstep) with "
                                              "dispersed initial states, gusts and vehicle errors, on Dask.",
                       epilog="exit codes: 0 every run landed (--rerun: every replay repeated its row), "
                              "1 not all, 2 bad input, 130 interrupted (rerun the command to resume)")
    p.add_argument("--out", required=True, type=folder, metavar="DIR",
                   help="campaign folder (created; a rerun of the command resumes it)")
    p.add_argument("--runs", type=int_range(1, MAX_RUNS), default=None, metavar="N",
                   help=f"runs 0 .. N-1, at most {MAX_RUNS} (required unless --rerun)")
    p.add_argument("--seed", type=seed_type, default=0, help="run k draws from default_rng([seed, k]) (default 0)")
    p.add_argument("--dispersions", type=Path, default=None, metavar="FILE.json",
                   help="what is dispersed and how much (docs/campaign.md; default: the paper's box, "
                        "gusts 'any', a realistic vehicle with mass, drag, thrust, delay and lag errors)")
    p.add_argument("--rerun", type=run_list, default=None, metavar="K,K,...",
                   help="fly these recorded runs again here, one at a time, from their inputs.json, and "
                        "compare with their rows (results.csv is not touched)")
    p.add_argument("--timeout", type=float_range(1.0, 3600.0), default=300.0, metavar="S",
                   help="wall seconds a run may take before its node is killed (default %(default)s)")
    p.add_argument("--telemetry", action="store_true",
                   help="log each run's node telemetry (on a Zenoh network of the run's own) into "
                        "runs/NNNNNN/telemetry/ (docs/campaign.md)")
    add_scheduler_arguments(p, int_range(1, MAX_WORKERS), MAX_WORKERS)
    return p


def load_dispersions(path: Path | None):
    from mavguide.campaign import DispersionError, Dispersions, dispersions_from_dict

    if path is None:
        return Dispersions()
    try:
        return dispersions_from_dict(read_json_file(path, "--dispersions"))
    except DispersionError as exc:
        raise UsageError(f"--dispersions {path}: {exc}") from None


def _log(message: str) -> None:
    print(f"{PROG}: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--serve"]:
        return serve(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    scheduler = check_scheduler_arguments(parser, args)
    if args.rerun is None and args.runs is None:
        parser.error("--runs is required (or --rerun K,... to replay recorded runs)")
    from mavguide.campaign import FolderError, rerun, run_campaign
    from mavguide.executor import ExecutorError, clock

    try:
        if args.rerun is not None:
            return _replay(rerun(args.out, args.rerun, timeout=args.timeout))
        dispersions = load_dispersions(args.dispersions)
        result = run_campaign(dispersions, args.out, args.runs, args.seed, scheduler=scheduler,
                              workers=args.workers, command=argv, log=_log, timeout=args.timeout,
                              telemetry=args.telemetry)
    except (UsageError, FolderError, ExecutorError) as exc:
        return fail(PROG, str(exc))
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; the finished runs are saved in {args.out}. "
              "Rerun the same command to resume.", file=sys.stderr)
        return 130
    if result.figure_note:
        _log(result.figure_note)
    counts = ", ".join(f"{n} {status}" for status, n in sorted(result.counts.items()))
    _log(f"wrote {result.report} ({result.runs_flown} runs flown, {clock(result.wall_s)} wall; "
         f"in the folder: {counts})")
    if result.runs_lost:
        _log(f"{result.runs_lost} run(s) lost: every worker that flew them died; recorded as failed")
    landed = result.counts.get("landed", 0)
    return 0 if landed == sum(result.counts.values()) else 1


def _replay(replays) -> int:
    for replay in replays:
        row = replay.row
        verdict = "identical" if replay.identical else "DIFFERS: " + "; ".join(replay.differences)
        print(f"run {replay.run}: {row.get('status')} eps_r {row.get('eps_r')} eps_v {row.get('eps_v')}: {verdict}")
    return 0 if all(r.identical for r in replays) else 1


#: The commands a warm process serves: their modules (each with ``main(argv) -> int``).
SERVED = {"plant-sim": "mavguide.cli.plant", "node": "mavguide.cli.node"}
#: What each imports lazily, loaded before the first request so that no run pays for it.
PRELOAD = {"plant-sim": ("plant_sim.app",), "node": ("mavguide.node.run", "mavguide.node.handshake")}


def serve(argv: list[str]) -> int:
    """A warm process: ``mavguide COMMAND ARGV`` once per request line on stdin, the same code a new process runs.

    A request is ``{"argv": [...], "stdout": PATH, "stderr": PATH}``: the run's file
    descriptors 1 and 2 go to those files. Replies are JSON lines on the process's
    stdout: ``{"serving": COMMAND}`` once the command's modules are loaded, then per run
    ``{"ready": true}`` once the node's link is bound (node only) and ``{"exit": CODE, "compiled": N}``
    (N: kernels compiled so far rather than loaded from numba's cache).
    Between runs SIGTERM is ignored: a stop meant for a run that just ended cannot end
    the process. End of stdin ends the process; so does a run that raised (its traceback
    is in the run's stderr), since its state is then unknown.
    """
    if len(argv) != 1 or argv[0] not in SERVED:
        return fail(PROG, f"--serve takes one of {', '.join(SERVED)}")
    command = argv[0]
    module = importlib.import_module(SERVED[command])
    for name in PRELOAD[command]:
        importlib.import_module(name)
    if command == "node":
        from mavguide.guidance.planning.algorithm1 import warm_up

        warm_up()  # the kernels, as every node run loads them first
    replies = os.fdopen(os.dup(1), "w")
    own_stderr = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)  # nothing but replies on the channel, whatever a run prints between runs

    def reply(**fields) -> None:
        replies.write(json.dumps(fields) + "\n")
        replies.flush()

    default_int = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    reply(serving=command, pid=os.getpid())
    try:
        for line in sys.stdin:
            request = json.loads(line)
            code, broken = _serve_one(module, command, request, reply)
            os.dup2(null, 1)
            os.dup2(own_stderr, 2)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGINT, default_int)
            reply(exit=code, compiled=_compiled())
            if broken:
                return 1
    except KeyboardInterrupt:
        return 130
    return 0


def _compiled() -> int:
    """Kernels this process compiled rather than loaded from numba's cache (the project's dispatchers)."""
    from mavguide.model.jit import Kernel

    count = 0
    for module in list(sys.modules.values()):
        if getattr(module, "__name__", "").startswith(("mavguide", "plant_sim")):
            count += sum(value.compiled() for value in vars(module).values() if isinstance(value, Kernel))
    return count


def _serve_one(module, command: str, request: dict, reply) -> tuple[int, bool]:
    """One run of the served command with its output in the request's files: (exit code, broken)."""
    with open(request["stdout"], "w") as out, open(request["stderr"], "w") as err:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        logging.root.handlers.clear()  # the command's logging.basicConfig then holds this run's stderr
        extra = {"ready": lambda: reply(ready=True)} if command == "node" else {}
        try:
            return int(module.main(list(request["argv"]), **extra) or 0), False
        except SystemExit as exc:
            return (exc.code if isinstance(exc.code, int) else 1), False
        except BaseException:
            traceback.print_exc()
            return 1, True
        finally:
            sys.stdout.flush()
            sys.stderr.flush()


if __name__ == "__main__":
    sys.exit(main())
