"""``mavguide log``: write Zenoh telemetry to files, losing nothing that arrives.

The files are described in :mod:`mavguide.telemetry.logger`. At exit the logger
prints a JSON summary (counts per key) on stdout.
"""
from __future__ import annotations

import json
import logging
import os
import sys
import threading
from pathlib import Path

from mavguide.cli.common import (
    ArgumentParser,
    UsageError,
    add_zenoh_arguments,
    fail,
    float_range,
    install_stop_handlers,
    int_range,
    zenoh_settings,
)
from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES

PROG = "mavguide log"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument("--key", default="mavguide/**", help="key expression (default: %(default)s)")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--name", help="logger name in its liveliness token (default: log-<host>-<pid>)")
    parser.add_argument("--no-mcap", action="store_true",
                        help="do not write telemetry.mcap (written by default, beside the other files)")
    parser.add_argument("--chunk-interval", type=float_range(0.01, 600.0), default=1.0, metavar="S",
                        help="close an MCAP chunk at least this often, seconds, in [0.01, 600]: what a "
                             "SIGKILL can cost the MCAP (default: %(default)s)")
    parser.add_argument("--tlog-clock", choices=("wall", "vehicle"), default="wall",
                        help="the tlog's time stamps: the publish time, or the vehicle's clock "
                             "(time_boot_ms; for lockstep flights, so log tools see the flight's "
                             "real duration) (default: %(default)s)")
    parser.add_argument("--flush-interval", type=float_range(1e-3, 60.0), default=0.05, metavar="S",
                        help="flush at least this often under load, seconds, in [0.001, 60] (default: %(default)s)")
    limits = parser.add_argument_group("resource limits")
    limits.add_argument("--queue", type=int_range(16, 1 << 20), default=4096, metavar="N",
                        help="samples the subscriber's channel holds before publishers are "
                             "back-pressured, in [16, 1048576] (default: %(default)s)")
    limits.add_argument("--max-lag", type=int_range(1, 1 << 20), default=1024, metavar="MIB",
                        help="MiB of telemetry.raw the deriving process (JSONL, CSV, tlog) may be behind "
                             "the receive loop, in [1, 1048576]; beyond it publishers are back-pressured. "
                             "On disk, not in memory: it bounds how late those files are and how long a "
                             "stop waits for them (default: %(default)s)")
    limits.add_argument("--max-open-files", type=int_range(1, 4096), default=LOG_MAX_OPEN_FILES, metavar="N",
                        help="CSV and tlog files open at once, in [1, 4096]; the least recently "
                             "used is closed and reopened on demand (default: %(default)s)")
    limits.add_argument("--max-files", type=int_range(1, 1 << 20), default=LOG_MAX_FILES, metavar="N",
                        help="distinct CSV and tlog files created, in [1, 1048576]; samples of "
                             "further files go to the JSONL only, counted as refused "
                             "(default: %(default)s)")
    limits.add_argument("--max-keys", type=int_range(1, 1 << 20), default=LOG_MAX_KEYS, metavar="N",
                        help="keys counted one by one in the summary, in [1, 1048576]; samples "
                             "of further keys are counted as other_keys (default: %(default)s)")
    limits.add_argument("--drain-timeout", type=float_range(0.0, 600.0), default=10.0, metavar="S",
                        help="on SIGINT/SIGTERM, keep receiving until the link is quiet, at most "
                             "this long, seconds, in [0, 600] (default: %(default)s)")
    add_zenoh_arguments(parser)
    return parser


def _check_output_folder(out: Path) -> None:
    """An output folder that cannot be made or written is a usage error (exit 2), found before logging."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create it ({exc.strerror})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: not writable")


#: Seconds a stop may take before the logger says what it is waiting for.
SLOW_STOP = 2.0


def _say_when_stopping_is_slow(stop: threading.Event, done: threading.Event) -> None:
    """After a burst the stop waits for the deriver and the MCAP writer (tens of seconds after a
    million samples): say so once, rather than seem hung."""
    stop.wait()
    if not done.wait(SLOW_STOP):
        print(f"{PROG}: stopping: writing the rest of the JSONL, CSV, tlog and MCAP from telemetry.raw "
              "(after a burst this takes a while; nothing is lost)", file=sys.stderr, flush=True)


def main(argv: list[str]) -> int:
    from mavguide.telemetry.config import ConfigError, build_config
    from mavguide.telemetry.files import LogFileError
    from mavguide.telemetry.logger import LoggerOptions, run_logger, summary

    args = build_parser().parse_args(argv)
    # The engine's warnings (file limit reached, files rebuilt after a crash) as one line each.
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format=f"{PROG}: %(message)s")
    options = LoggerOptions(key=args.key, out=args.out, flush_interval=args.flush_interval,
                            capacity=args.queue, max_open=args.max_open_files,
                            max_files=args.max_files, max_keys=args.max_keys,
                            drain_timeout=args.drain_timeout, mcap=not args.no_mcap,
                            chunk_interval=args.chunk_interval, tlog_clock=args.tlog_clock,
                            max_lag=args.max_lag << 20)
    if args.name:
        options.name = args.name
    try:
        _check_output_folder(args.out)
    except UsageError as exc:
        return fail(PROG, str(exc))
    stop = threading.Event()
    install_stop_handlers(stop)
    done = threading.Event()
    threading.Thread(target=_say_when_stopping_is_slow, args=(stop, done), daemon=True).start()
    try:
        stats = run_logger(options, build_config(zenoh_settings(args)), stop, lambda: print(
            f"{PROG}: {options.name} logging {options.key} to {options.out}", file=sys.stderr, flush=True))
    except (ConfigError, LogFileError, ValueError) as exc:
        return fail(PROG, str(exc))
    except OSError as exc:  # the disk failed while logging (full, gone): not a usage error
        return fail(PROG, str(exc), code=1)
    finally:
        done.set()
    report = summary(options, stats)
    for key, count in report["counts"].items():
        print(f"{count:>10}  {key}", file=sys.stderr)
    for what in ("other_keys", "refused", "dropped"):
        if report[what]:
            print(f"{report[what]:>10}  {what}", file=sys.stderr)
    print(f"{report['total']:>10}  total -> {options.out}", file=sys.stderr)
    if report["mcap"]:
        print(f"{'':>10}  mcap -> {report['mcap']}", file=sys.stderr)
    print(json.dumps(report), flush=True)
    return 0
