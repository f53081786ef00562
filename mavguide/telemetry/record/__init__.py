"""Recording and export, ``mavguide log``: the logger process (:mod:`.logger`) writes the recording
(:mod:`.raw`); :mod:`.export` writes the JSONL, CSV, tlog and MCAP files from it (:mod:`.files`: all
but the JSONL), as :class:`ExportOptions` say, for the logger when it stops and ``mavguide log export``
alike."""
from __future__ import annotations

from dataclasses import dataclass

from mavguide.defaults import LOG_MAX_FILES, LOG_MAX_KEYS, LOG_MAX_OPEN_FILES

__all__ = ["FORMATS", "TLOG_CLOCKS", "ExportOptions"]

FORMATS = ("jsonl", "csv", "tlog", "mcap")
TLOG_CLOCKS = ("wall", "vehicle")


@dataclass(frozen=True)
class ExportOptions:
    """What an export writes: ``formats`` (of :data:`FORMATS`); ``max_open``, ``max_files``: the CSV and
    tlog files open at once and made; ``max_keys``: keys counted one by one (and publishers tracked for
    gaps); ``tlog_clock``: ``wall`` (the publish time) or ``vehicle``
    (:class:`~mavguide.telemetry.record.export.VehicleClock`) for the tlog's stamps and the MCAP's log
    times (the MCAP's publish time is the wall time either way)."""

    formats: tuple[str, ...] = FORMATS
    max_open: int = LOG_MAX_OPEN_FILES
    max_files: int = LOG_MAX_FILES
    max_keys: int = LOG_MAX_KEYS
    tlog_clock: str = "wall"

    def __post_init__(self) -> None:
        if self.tlog_clock not in TLOG_CLOCKS:
            raise ValueError(f"tlog clock must be one of {', '.join(TLOG_CLOCKS)}, got {self.tlog_clock!r}")
