"""Unit tests of the telemetry pieces that need no Zenoh session."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from mavguide.mavlink.framing import frame_length
from mavguide.telemetry.network import keys
from mavguide.telemetry.record.files import CsvFile, flatten
from mavguide.telemetry.record.raw import LogFileError

pytestmark = pytest.mark.timeout(30)
MAV = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def _frame(msg) -> bytes:
    return msg.pack(MAV)


def test_encode_json_numpy_nan_and_bad_values():
    body = {"v": np.array([1.0, 2.0]), "n": np.float64("nan"), "i": np.int64(3), "x": [math.inf]}
    assert json.loads(keys.encode_json(body)) == {"v": [1.0, 2.0], "n": None, "i": 3, "x": [None]}
    with pytest.raises(TypeError, match="cannot encode"):
        keys.encode_json({"s": {1, 2}})


_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4), max_leaves=20)


def _nan_to_none(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.text(), _JSON_VALUES, max_size=6))
def test_encode_json_reads_back_as_the_standard_librarys_encoding(fields):
    """orjson's bytes differ from json.dumps' (UTF-8, exponent style) but mean the same values."""
    text = keys.encode_json(fields)
    assert b"\n" not in text
    assert json.loads(text) == _nan_to_none(fields)


def test_encode_json_falls_back_to_the_standard_library_for_what_orjson_refuses():
    # A key that is not a string, an integer past 64 bits: orjson refuses both, json writes them.
    assert json.loads(keys.encode_json({1: 2, "big": 2**70, "n": [math.nan]})) == \
        {"1": 2, "big": 2**70, "n": [None]}
    with pytest.raises(TypeError, match="cannot encode object as JSON"):
        keys.encode_json({"o": object()})


def test_encoded_payloads_take_their_own_size_in_memory():
    """A publisher's queue holds up to 65536 payloads: each must cost its length, not the 4 KiB
    orjson wrote it into (20000 states took 80 MB before the copy, 5 MB after)."""
    code = """
import re
from mavguide.telemetry.network import keys
def rss():
    return int(re.search(r"VmRSS:\\s+(\\d+)", open("/proc/self/status").read()).group(1)) / 1024
state = {"t": 1.0, "pos_ned": [1.0, 2.0, -900.0], "vel_ned": [0.1, 0.2, 30.0], "mode": "OFFBOARD", "seq": 7}
before = rss()
held = [keys.encode_json({**state, "seq": i}) for i in range(20000)]
print(rss() - before, sum(map(len, held)) / 2**20)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    grown, payload_mb = map(float, out.stdout.split())
    assert grown < 4 * payload_mb + 4, (grown, payload_mb)


def test_key_chunks():
    assert keys.check_chunk("rocket-1.a_b", "vehicle") == "rocket-1.a_b"
    for bad in ("", "a/b", "*", "@x", ".hidden", "a b"):
        with pytest.raises(ValueError):
            keys.check_chunk(bad, "vehicle")
    assert keys.split_key("mavguide/r1/mavlink/HEARTBEAT") == ("r1", "mavlink/HEARTBEAT")
    assert keys.split_key("other/x") == (None, "other/x")
    assert keys.alive_key("logger", "L1", "ab12") == "mavguide/@alive/logger/L1/ab12"
    assert keys.alive_name("mavguide/@alive/logger/L1/ab12") == "L1"


def test_frame_length_v1_v2_signed():
    v2 = _frame(mavlink2.MAVLink_heartbeat_message(9, 0, 1, 0, 3, 3))
    assert frame_length(v2) == len(v2)
    assert frame_length(b"\xfe\x05") == 6 + 5 + 2
    assert frame_length(b"\xfd\x05\x01") == 10 + 5 + 2 + 13
    assert frame_length(b"\x00abc") is None


def test_csv_fixed_columns_extra_and_reopen(tmp_path):
    path = tmp_path / "v.event.csv"
    csv_file = CsvFile(path)
    csv_file.write(1.0, None, {"event": "armed", "t": 0.5}, "a1b2", 7)
    csv_file.write(2.0, 2.0, {"event": "mode", "t": 1.0, "mode": "line\nbreak"})
    columns = csv_file.columns
    csv_file.close()
    csv_file = CsvFile(path, columns)  # reopened by the pool: keeps the header
    csv_file.write(4.0, 4.0, {"event": "landed", "t": 2.0})
    csv_file.close()
    lines = path.read_text().splitlines()
    assert lines[0] == "rx,ts,event,t,zid,eid,extra"
    assert len(lines) == 4
    assert lines[1] == "1.0,,armed,0.5,a1b2,7,"  # the publisher of every row (empty: none known)
    assert lines[2].startswith("2.0,2.0,mode,1.0,,,")
    assert '"{""mode"": ""line\\nbreak""}"' in lines[2]


def test_flatten():
    assert flatten({"p": [1, 2], "q": {"r": None}, "e": []}) == {"p.0": 1, "p.1": 2, "q.r": None,
                                                                 "e": []}


def test_raw_file_round_trips_and_a_second_logger_is_refused(tmp_path):
    from mavguide.telemetry.record.raw import NONE, RAW_NAME, RawAppender, lock_folder, read_records

    path = tmp_path / RAW_NAME
    frame = _frame(mavlink2.MAVLink_heartbeat_message(9, 0, 129, 6 << 16, 4, 3))
    lock = lock_folder(tmp_path)
    raw = RawAppender(path)
    raw.write(b"mavguide/r/state", 1.5, 1.25, b"application/json", b'{"t":1}', b"pub/0", b"a1b2", 7)
    raw.write(b"mavguide/r/mavlink/HEARTBEAT", 2.5, math.nan, b"application/mavlink", frame, None, None, NONE)
    with pytest.raises(LogFileError, match="another mavguide log"):
        lock_folder(tmp_path)
    raw.close()
    os.close(lock)
    expected = [("mavguide/r/state", 1.5, 1.25, "application/json", b'{"t":1}', "pub/0", "a1b2", 7),
                ("mavguide/r/mavlink/HEARTBEAT", 2.5, None, "application/mavlink", frame, None, None, None)]
    assert [r for _, r in read_records(path)] == expected
    again = RawAppender(path)  # a restart appends
    assert again.continued == path.stat().st_size
    again.write(b"k", 3.0, 3.0, b"text/plain", b"x", None, None, NONE)
    again.close()
    assert [r for _, r in read_records(path)][:2] == expected
    path.write_bytes(b"not ours, longer than a header")
    with pytest.raises(LogFileError, match="not a recording of mavguide log"):
        RawAppender(path)


def _recording(path, n: int) -> list:
    from mavguide.telemetry.record.raw import NONE, RawAppender

    raw = RawAppender(path)
    for i in range(n):
        raw.write(b"mavguide/r/state", 1000.0 + i, 999.0 + i, b"application/json", b'{"i":%d}' % i, b"pub/%d" % i,
                  b"a1b2", 7 if i % 2 else NONE)
    raw.close()
    from mavguide.telemetry.record.raw import read_records
    return list(read_records(path))


def test_a_bad_length_field_costs_only_its_record(tmp_path):
    """One bad length field in the middle: the reader resynchronises on the next record."""
    from mavguide.telemetry.record.raw import RECORD, ReadStats, read_records

    path = tmp_path / "telemetry.raw"
    records = _recording(path, 6001)
    data = bytearray(path.read_bytes())
    offset = records[3000][0]
    data[offset + 8:offset + 12] = (1 << 31).to_bytes(4, "little")  # the payload length
    path.write_bytes(data)
    stats = ReadStats()
    left = [r for _, r in read_records(path, stats)]
    assert left == [r for k, (_, r) in enumerate(records) if k != 3000]
    assert stats.damaged == 1 and stats.skipped_bytes == records[3001][0] - offset
    # A plausible length, pointing inside the next record: the CRC tells.
    data[offset + 8:offset + 12] = (40).to_bytes(4, "little")
    path.write_bytes(data)
    assert len(list(read_records(path))) == 6000
    assert RECORD.size == 48


def test_a_zeroed_block_and_a_flipped_byte_cost_only_the_damaged_records(tmp_path):
    from mavguide.telemetry.record.raw import ReadStats, read_records

    path = tmp_path / "telemetry.raw"
    records = _recording(path, 3000)
    offsets = [o for o, _ in records]
    data = bytearray(path.read_bytes())
    start, end = offsets[1000] + 17, offsets[1000] + 17 + 4096  # a block zeroed, across records
    data[start:end] = bytes(end - start)
    data[offsets[2500] + 60] ^= 0x40  # one byte of a payload
    path.write_bytes(data)
    stats = ReadStats()
    left = [r for _, r in read_records(path, stats)]
    damaged = {k for k, o in enumerate(offsets) if o < end and (offsets[k + 1] if k + 1 < len(offsets)
                                                                 else len(data)) > start} | {2500}
    assert left == [r for k, (_, r) in enumerate(records) if k not in damaged]
    assert stats.damaged == 2 and len(damaged) < 50


def test_a_torn_end_costs_only_the_torn_record_and_a_restart_appends_after_it(tmp_path):
    from mavguide.telemetry.record.raw import NONE, RawAppender, read_records

    path = tmp_path / "telemetry.raw"
    records = _recording(path, 10)
    with open(path, "ab") as f:  # a record cut short, as a kill can leave
        f.write(path.read_bytes()[records[3][0]:records[4][0] - 5])
    raw = RawAppender(path)
    raw.write(b"mavguide/r/state", 2.0, 2.0, b"application/json", b"{}", None, None, NONE)
    raw.close()
    left = [r for _, r in read_records(path)]
    assert left[:10] == [r for _, r in records] and len(left) == 11 and left[10][4] == b"{}"


def test_a_sequence_of_digits_int_cannot_read_is_no_sequence(tmp_path):
    """A publisher's attachment ``<name>/<seq>`` whose seq is digits to str.isdigit() but not to int()
    ("²"): the export (its gap count and the MCAP's sequence numbers alike) takes it for none (it raised
    ValueError)."""
    from mavguide.telemetry.record import ExportOptions
    from mavguide.telemetry.record.export import export
    from mavguide.telemetry.record.raw import NONE, RawAppender

    raw = RawAppender(tmp_path / "telemetry.raw")
    for source in ("pub/1", "pub/²", "pub/2"):
        raw.write(b"mavguide/r/state", 1.0, 1.0, b"application/json", b'{"i":1}', source.encode(), None, NONE)
    raw.close()
    stats = export(tmp_path, ExportOptions())
    assert stats.total == 3 and stats.gaps == {} and stats.mcap_samples == 3
    assert len((tmp_path / "telemetry.jsonl").read_text().splitlines()) == 3
