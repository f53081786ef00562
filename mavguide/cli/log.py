"""``mavguide log``: record Zenoh telemetry, losing nothing that arrives, and export it to files.

The files are described in :mod:`mavguide.telemetry.record.logger`. At exit the logger
prints a JSON summary (counts per key) on stdout.  ``mavguide log export DIR``
writes the exports of a recording by hand (after a crash, or other formats).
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
                        help="do not export telemetry.mcap on stop (exported by default, beside the other files)")
    _add_export_arguments(parser)
    parser.add_argument("--flush-interval", type=float_range(1e-3, 60.0), default=0.05, metavar="S",
                        help="write the recording at least this often under load, seconds, in [0.001, 60]: "
                             "what a kill -9 can cost (default: %(default)s)")
    limits = parser.add_argument_group("resource limits")
    limits.add_argument("--queue", type=int_range(16, 1 << 20), default=4096, metavar="N",
                        help="samples the subscriber's channel holds before publishers are "
                             "back-pressured, in [16, 1048576] (default: %(default)s)")
    _add_limit_arguments(limits)
    limits.add_argument("--drain-timeout", type=float_range(0.0, 600.0), default=10.0, metavar="S",
                        help="on SIGINT/SIGTERM, keep receiving until the link is quiet, at most "
                             "this long, seconds, in [0, 600] (default: %(default)s)")
    add_zenoh_arguments(parser)
    return parser


def _add_export_arguments(parser) -> None:
    parser.add_argument("--tlog-clock", choices=("wall", "vehicle"), default="wall",
                        help="the tlog's time stamps and the MCAP's log times: the publish time, or the "
                             "vehicle's clock (time_boot_ms; for lockstep and sped-up flights, so log tools "
                             "see the flight's real duration; the MCAP keeps the wall time as publish time) "
                             "(default: %(default)s)")


def _add_limit_arguments(limits) -> None:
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
    """After a burst the stop waits for the exports (tens of seconds after a million samples): say so
    once, rather than seem hung."""
    stop.wait()
    if not done.wait(SLOW_STOP):
        print(f"{PROG}: stopping: exporting the JSONL, CSV, tlog and MCAP from telemetry.raw "
              "(after a burst this takes a while; nothing is lost)", file=sys.stderr, flush=True)


def build_export_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=f"{PROG} export", description="write the exports of a recording "
                            "(telemetry.raw) anew: the same recording gives the same files")
    parser.add_argument("dir", type=Path, help="the logger's output directory")
    parser.add_argument("--format", type=_formats, default="jsonl,csv,tlog,mcap", metavar="F,...",
                        help="the files written, of jsonl, csv, tlog, mcap (default: %(default)s)")
    _add_export_arguments(parser)
    _add_limit_arguments(parser.add_argument_group("resource limits"))
    return parser


def _formats(text: str) -> tuple[str, ...]:
    import argparse

    formats = tuple(dict.fromkeys(f.strip() for f in text.split(",")))
    bad = [f for f in formats if f not in ("jsonl", "csv", "tlog", "mcap")]
    if bad or not formats:
        raise argparse.ArgumentTypeError(f"unknown format {', '.join(bad) or repr(text)}; "
                                         "choose from jsonl, csv, tlog, mcap")
    return formats


def _export_options(args, formats: tuple[str, ...]):
    """The ExportOptions of the command line's export and limit arguments."""
    from mavguide.telemetry.record import ExportOptions

    return ExportOptions(formats, args.max_open_files, args.max_files, args.max_keys, args.tlog_clock)


def export_main(argv: list[str]) -> int:
    args = build_export_parser().parse_args(argv)
    from mavguide.telemetry.record.export import export
    from mavguide.telemetry.record.raw import LogFileError, lock_folder

    if not args.dir.is_dir():
        return fail(f"{PROG} export", f"{args.dir}: no such directory")
    try:
        lock = lock_folder(args.dir)
        try:
            stats = export(args.dir, _export_options(args, args.format))
        finally:
            os.close(lock)
    except LogFileError as exc:
        return fail(f"{PROG} export", str(exc))
    except OSError as exc:
        return fail(f"{PROG} export", str(exc), code=1)
    print(json.dumps({"out": str(args.dir), "formats": list(args.format), "total": stats.total,
                      "repaired": stats.repaired, "mcap_samples": stats.mcap_samples}), flush=True)
    return 0


def main(argv: list[str]) -> int:
    if argv[:1] == ["export"]:
        return export_main(argv[1:])
    args = build_parser().parse_args(argv)
    from mavguide.telemetry.network.config import ConfigError, build_config
    from mavguide.telemetry.record.logger import LoggerOptions, run_logger, summary
    from mavguide.telemetry.record.raw import LogFileError

    # The engine's warnings (file limit reached, files rebuilt after a crash) as one line each.
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format=f"{PROG}: %(message)s")
    from mavguide.telemetry.record import FORMATS

    formats = tuple(f for f in FORMATS if f != "mcap" or not args.no_mcap)
    options = LoggerOptions(key=args.key, out=args.out, flush_interval=args.flush_interval, capacity=args.queue,
                            drain_timeout=args.drain_timeout, export=_export_options(args, formats))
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
