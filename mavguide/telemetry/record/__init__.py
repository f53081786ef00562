"""Recording and export, ``mavguide log``: the logger process (:mod:`.logger`) writes the recording
(:mod:`.raw`); :mod:`.export` writes the JSONL, CSV, tlog (:mod:`.writer`, :mod:`.files`,
:mod:`.csvrow`) and MCAP (:mod:`.mcap_log`) files from it."""
