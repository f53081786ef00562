"""Exports of a recording: ``telemetry.jsonl``, a CSV per JSON topic, a tlog per vehicle, ``telemetry.mcap``.

:func:`export` reads ``telemetry.raw`` from its start (:func:`~mavguide.telemetry.record.raw.read_records`,
bounded memory) and writes every chosen file anew through :class:`~mavguide.telemetry.record.writer.LogWriter`:
into a folder of its own inside the output folder, each file then renamed over the one before.  The
same recording gives the same files, however often it is exported.  The logger exports when it stops
normally; ``mavguide log export DIR`` does it by hand (after a crash, or for other formats).
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES
from mavguide.telemetry.record.raw import RAW_NAME, LogFileError, ReadStats, read_records
from mavguide.telemetry.record.writer import LogStats, LogWriter

__all__ = ["FORMATS", "ExportOptions", "export"]

FORMATS = ("jsonl", "csv", "tlog", "mcap")
WORK_NAME = ".export"


@dataclass(frozen=True)
class ExportOptions:
    """What an export writes: ``formats`` (of :data:`FORMATS`), the file limits and the clock."""

    formats: tuple[str, ...] = FORMATS
    max_open: int = LOG_MAX_OPEN_FILES
    max_files: int = LOG_MAX_FILES
    max_keys: int = LOG_MAX_KEYS
    tlog_clock: str = "wall"


def export(out: Path, options: ExportOptions, count_from: int = 0) -> LogStats:
    """Write the chosen exports of ``out``'s recording; what they hold.

    The statistics count the records from byte ``count_from`` of the recording on (a logger's own
    session of a continued recording); ``repaired`` counts the damaged bytes skipped in the whole file.
    The caller holds the folder's lock.

    Raises
    ------
    LogFileError
        No recording in ``out``, or it is not one.
    """
    path = out / RAW_NAME
    if not path.is_file():
        raise LogFileError(f"{out}: no {RAW_NAME} to export")
    work = out / WORK_NAME
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        writer = LogWriter(work, set(options.formats), options.max_open, options.max_files, options.max_keys,
                           options.tlog_clock)
        read = ReadStats()
        counting = count_from == 0
        for offset, record in read_records(path, read):
            if not counting and offset >= count_from:
                writer.new_session()
                counting = True
            writer.write(*record)
        stats = writer.close()
        if read.skipped_bytes:
            stats.repaired[RAW_NAME] = read.skipped_bytes
        for name in sorted(os.listdir(work)):
            os.replace(work / name, out / name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return stats
