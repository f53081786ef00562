"""The deriving process: follows ``telemetry.raw`` and writes the JSONL, CSV and tlog files.

Decoding MAVLink and writing CSV rows cost several times what receiving a sample
does, so the logger's receive loop only appends raw samples
(:mod:`~mavguide.telemetry.raw`) and this child process runs the
:class:`~mavguide.telemetry.writer.LogWriter` on them (and, through it, the MCAP
writer).  A burst makes it lag, never the receive loop; it catches up once the
burst is over.  The logger writes a byte on its standard input after each flush
(a wake-up) and closes it to stop: the deriver then reads the raw file to its end,
closes the files and prints the writer's statistics as JSON.  SIGINT and SIGTERM
are ignored (a Ctrl-C reaches the terminal's whole process group; the logger handles
it and stops the deriver as above).  It dies with the logger: the kernel sends it
``PARENT_DIED`` and it exits once any write in progress is done, so a kill -9 of the
logger leaves whole JSONL lines, and what a killed writer leaves otherwise; the next
start derives the JSONL lines still missing from the raw file, then rebuilds the CSV
and tlog tail from the JSONL as before.

The n-th record of the raw file is JSONL line ``base + n`` (``base``: the header's
line count), so a restart skips the records the JSONL already holds.

Started by :class:`Deriver` with the writer's options as JSON (argument 1); its first
line on stdout is ``ready`` or ``error <message>``.
"""
from __future__ import annotations

import ctypes
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import fields
from pathlib import Path

from mavguide.telemetry.files import LogFileError
from mavguide.telemetry.raw import HEADER, RAW_NAME, count_lines, parse_records, read_base
from mavguide.telemetry.writer import JSONL_NAME, LogStats, LogWriter

__all__ = ["Deriver", "derive"]

READ_BLOCK = 1 << 20
#: Default of the most bytes of the raw file the deriver may be behind the receive loop (about 4.5
#: million samples of a landing, 2-3 minutes of deriving): a burst up to that is taken at the receive
#: loop's speed, longer ones at the deriver's.  The lag is on disk: the deriver reads 1 MiB at a time.
MAX_LAG = 1 << 30
#: Far below the receive loop (nice 0): a woken receive loop, publisher or reader of the files
#: takes the CPU from it at once (at nice 5 the p99 to file was ~0.2 ms longer).
NICENESS = 15
COALESCE = 0.01  # s, the longest a caught-up deriver waits after a wake-up
ENTRY = "import sys; from mavguide.telemetry.derive import main; sys.exit(main())"
PR_SET_PDEATHSIG = 1


#: Sent by the kernel when the logger dies (PR_SET_PDEATHSIG); the handler exits at once.
PARENT_DIED = signal.SIGUSR1


def _child_signals() -> None:
    """In the child before it runs: the logger alone decides when it stops (it closes the child's
    standard input), so a Ctrl-C or a SIGTERM to the terminal's whole process group does not
    kill it mid-file; and it hears of the logger's death."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # kept by the new interpreter: it sees SIGINT ignored
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, PARENT_DIED)


def _parent_died(signum, frame) -> None:
    # Not SIGKILL from the kernel: a fatal signal cuts a regular file's write short, and a killed
    # logger's deriver, preempted in a large write under load, left half a JSONL line. A handled
    # signal lets the write finish; this runs after it, and leaves what a killed writer leaves.
    os._exit(3)


class Deriver:
    """The logger's handle on its deriving process.

    Raises
    ------
    LogFileError
        The writer could not open the directory (its message).
    """

    def __init__(self, out: Path, writer_options: dict):
        import mavguide

        root = str(Path(mavguide.__file__).resolve().parents[1])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        self.proc = subprocess.Popen([sys.executable, "-c", ENTRY, json.dumps({"out": str(out), **writer_options})],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                     preexec_fn=_child_signals)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._out = self.proc.stdout.fileno()
        first = self._line()
        if first != "ready":
            self.proc.stdin.close()
            self.proc.wait()
            raise LogFileError(first.removeprefix("error ") or f"the deriving process failed ({self.proc.returncode})")
        self._wake = self.proc.stdin.fileno()
        os.set_blocking(self._wake, False)
        os.set_blocking(self._out, False)
        self.progress = HEADER.size  # raw offset it has derived up to
        self._pending = b""
        self._gone = False

    def _line(self) -> str:
        """One line of its stdout, unbuffered (what follows stays in the pipe)."""
        data = b""
        while not data.endswith(b"\n") and (byte := os.read(self._out, 1)):
            data += byte
        return data.decode().strip()

    def _read_progress(self, block: bool) -> None:
        while True:
            if block:
                select.select([self._out], [], [])
            try:
                data = os.read(self._out, 65536)
            except BlockingIOError:
                return
            if not data:
                self._gone = True
                return
            *lines, self._pending = (self._pending + data).split(b"\n")
            if lines:
                self.progress = int(lines[-1])
            block = False

    def keep_up(self, written: int, max_lag: int = MAX_LAG) -> None:
        """Wait while it is more than ``max_lag`` bytes of the raw file behind ``written``.

        The receive loop then stops taking samples: the channel fills and the publishers
        are back-pressured, as when the receive loop itself is the slower.
        """
        self._read_progress(block=False)
        while written - self.progress > max_lag and not self._gone:
            self._read_progress(block=True)

    def wake(self) -> None:
        """New records are on disk (never blocks: a full pipe means wake-ups are pending)."""
        try:
            os.write(self._wake, b".")
        except (BlockingIOError, BrokenPipeError):
            pass

    def close(self, timeout: float = 600.0) -> LogStats | None:
        """Stop it once it has read the raw file to its end; the writer's statistics (None: it failed)."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        try:
            os.set_blocking(self._out, True)
            out = self._pending + self.proc.stdout.read()
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None
        lines = out.decode().strip().splitlines()
        if self.proc.returncode != 0 or not lines:
            return None
        values = json.loads(lines[-1])
        for name in ("counts", "errors"):
            values[name] = Counter(values[name])
        return LogStats(**values)


def _first_record(out: Path) -> int:
    """Offset in the raw file of the first record the JSONL does not hold yet."""
    path = out / RAW_NAME
    skip = max(0, count_lines(out / JSONL_NAME) - (read_base(path) or 0))
    pos, pending = HEADER.size, b""
    with open(path, "rb") as f:
        f.seek(pos)
        while skip and (block := f.read(READ_BLOCK)):
            data = memoryview(pending + block)
            end = 0
            for stop, _ in parse_records(data):
                end = stop
                skip -= 1
                if not skip:
                    break
            pos += end
            pending = bytes(data[end:])
    return pos  # past the end when the JSONL holds more: derive only what comes


def derive(writer: LogWriter, raw_path: Path, start: int, wake_fd: int, flush_interval: float) -> None:
    """Write every record of the raw file from offset ``start`` until ``wake_fd`` closes and it is read."""
    stopping = False
    pending = b""
    last_flush = time.monotonic()
    with open(raw_path, "rb") as f:
        f.seek(start)
        while True:
            block = f.read(READ_BLOCK)
            if block:
                data = pending + block if pending else block
                end = 0
                write = writer.write
                for stop, record in parse_records(data):
                    write(*record)
                    end = stop
                pending = bytes(data[end:])
                start += len(block)
                os.write(1, b"%d\n" % (start - len(pending)))  # progress, for the receive loop's bound
                now = time.monotonic()
                if now - last_flush > flush_interval:
                    writer.flush()
                    last_flush = now
                continue
            writer.flush_jsonl()  # caught up: the JSONL is on its way to disk at once
            if stopping:
                writer.flush()
                return
            if not select.select([wake_fd], [], [], flush_interval)[0]:
                # Quiet for a flush interval: the CSV and tlog too (while samples keep coming,
                # they are flushed every flush interval above).
                writer.flush()
                last_flush = time.monotonic()
                select.select([wake_fd], [], [])
            if not os.read(wake_fd, 65536):
                stopping = True  # read to the end once more, then finish
            else:
                # Woken at every flush of the receive loop: take a few at a time, so that at a
                # landing's rate this process does not wake for each sample and crowd the receive loop.
                time.sleep(COALESCE)


def main(argv: list[str] | None = None) -> int:
    signal.signal(PARENT_DIED, _parent_died)
    options = json.loads((sys.argv[1:] if argv is None else argv)[0])
    out = Path(options.pop("out"))
    flush_interval = options.pop("flush_interval")
    try:
        writer = LogWriter(out, **options)
        start = _first_record(out)
    except (LogFileError, ValueError, OSError) as exc:
        print(f"error {exc}", flush=True)
        return 2
    # Niced after the writer started the MCAP writer, which nices itself further, on its own.
    os.nice(NICENESS)
    print("ready", flush=True)
    try:
        derive(writer, out / RAW_NAME, start, sys.stdin.fileno(), flush_interval)
    finally:
        writer.close()
    # Not dataclasses.asdict: it turns a Counter's items into counted tuples.
    print(json.dumps({f.name: getattr(writer.stats, f.name) for f in fields(writer.stats)}), flush=True)
    return 0
