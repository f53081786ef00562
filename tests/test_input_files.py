"""Hostile input files and folders, through the real command line: one line, exit 2, at once.

Every JSON input file (a profile, a wind file, dispersions, a folder's settings) is
read by :mod:`mavguide.jsonfile`: a FIFO, a device or a directory is refused before it
is read (a FIFO used to block the open for ever), and an integer longer than any field
holds is refused before Python converts it (a traceback past 4300 digits, an
OverflowError past 309). A ``settings.json`` that is not an object, a profile factor
outside its physical range and a log folder whose files are unusable are refused too.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import mounted_tmpfs
from support.plant import REPO_ROOT

from mavguide.launcher import child_env

pytestmark = pytest.mark.timeout(120)

#: Seconds a refusal may take: the interpreter's start and the imports, on a loaded machine.
REFUSAL_S = 60


def mavguide(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavguide", *args], capture_output=True, text=True,
                          env=child_env(), cwd=REPO_ROOT, timeout=REFUSAL_S, stdin=subprocess.DEVNULL)


def assert_refused(proc: subprocess.CompletedProcess, command: str, *needles: str) -> str:
    """Exit 2 and a single ``mavguide COMMAND: error: ...`` line holding every needle; the line."""
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(f"mavguide {command}: error: "), proc.stderr
    for needle in needles:
        assert needle in proc.stderr, proc.stderr
    return proc.stderr


def _big_integer(digits: int, where: str) -> str:
    number = "1" + "0" * (digits - 1)
    return {"profile": f'{{"mass_factor": {number}}}', "wind": f'{{"t": [], "w": [[{number}, 0]]}}',
            "dispersions": f'{{"r0_low": [{number}, 0, 9000]}}'}[where]


#: The commands that read a JSON input file: (command, flags before the file's flag, the file's flag, its kind).
READERS = {
    "plant-sim --profile": ("plant-sim", (), "--profile", "profile"),
    "plant-sim --wind-file": ("plant-sim", (), "--wind-file", "wind"),
    "node --profile": ("node", (), "--profile", "profile"),
    "node --oracle-wind": ("node", (), "--oracle-wind", "wind"),
    "campaign --dispersions": ("campaign", ("--runs", "1"), "--dispersions", "dispersions"),
}


def _argv(reader: str, path: Path, tmp_path: Path) -> tuple[str, list[str]]:
    command, before, flag, _ = READERS[reader]
    out = ("--out", str(tmp_path / "out")) if command == "campaign" else ()
    return command, [command, *out, *before, flag, str(path)]


@pytest.mark.parametrize("digits", [5000, 400])
@pytest.mark.parametrize("reader", sorted(READERS))
def test_an_integer_longer_than_any_field_is_one_line(tmp_path, reader, digits):
    path = tmp_path / "big.json"
    path.write_text(_big_integer(digits, READERS[reader][3]))
    command, argv = _argv(reader, path, tmp_path)
    assert_refused(mavguide(*argv), command, f"{path} holds an integer of {digits} digits (at most 308")


@pytest.fixture
def fifo(tmp_path) -> Path:
    path = tmp_path / "input.json"
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
@pytest.mark.parametrize("reader", sorted(READERS))
def test_a_file_that_is_not_a_regular_file_is_refused_at_once(tmp_path, fifo, reader, kind):
    path = {"fifo": fifo, "device": Path("/dev/zero"), "directory": tmp_path}[kind]
    what = {"fifo": "a FIFO", "device": "a character device", "directory": "a directory"}[kind]
    command, argv = _argv(reader, path, tmp_path)
    assert_refused(mavguide(*argv), command, f"{path} is not a regular file ({what})")


@pytest.mark.parametrize("content, kind", [("[1]", "array"), ("null", "null"), ('"x"', "string")])
@pytest.mark.parametrize("argv", [("campaign", "--runs", "1"), ("campaign", "--rerun", "0"),
                                  ("experiment", "--runs", "1")])
def test_a_settings_json_that_is_not_an_object_is_one_line(tmp_path, argv, content, kind):
    out = tmp_path / "out"
    out.mkdir()
    (out / "settings.json").write_text(content + "\n")
    line = assert_refused(mavguide(*argv, "--out", str(out)), argv[0],
                          f"{out / 'settings.json'}: not a JSON object (a JSON {kind})")
    assert "use another --out" in line or "not a campaign folder" in line


@pytest.mark.parametrize("command", ["campaign", "experiment"])
def test_a_settings_json_fifo_is_refused_at_once(tmp_path, command):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "settings.json")
    assert_refused(mavguide(command, "--out", str(out), "--runs", "1"), command, "is not a regular file (a FIFO)")


FACTOR_WHY = "a factor of 10 either way of the nominal vehicle"


@pytest.mark.parametrize("field", ["mass_factor", "cd_factor", "area_factor"])
@pytest.mark.parametrize("value", ["1e-300", "0.05", "100"])
def test_a_profile_factor_beyond_a_physical_vehicle_is_refused_with_the_reason(tmp_path, field, value):
    path = tmp_path / "profile.json"
    path.write_text(f'{{"{field}": {value}}}')
    assert_refused(mavguide("plant-sim", "--profile", str(path)), "plant-sim",
                   f"{field} must be in [0.1, 10], got {float(value):g} ({FACTOR_WHY}")
    flag = "--" + field.replace("_", "-")
    assert_refused(mavguide("plant-sim", flag, value), "plant-sim", f"argument {flag}: must be in [0.1, 10]")


def test_dispersions_with_a_vehicle_of_no_mass_are_refused(tmp_path):
    path = tmp_path / "d.json"
    path.write_text('{"vehicle": {"mass_factor": 1e-300}}')
    assert_refused(mavguide("campaign", "--out", str(tmp_path / "out"), "--runs", "1", "--dispersions", str(path)),
                   "campaign", "vehicle: mass_factor must be in [0.1, 10], got 1e-300")


# ----------------------------------------------------------------------------- the log folder
@pytest.mark.parametrize("name", ["telemetry.raw", "telemetry.jsonl", "telemetry.mcap", ".mavguide-log.lock"])
@pytest.mark.parametrize("kind", ["fifo", "directory"])
def test_a_log_folder_whose_file_is_unusable_is_one_line_exit_2(tmp_path, name, kind):
    out = tmp_path / "log"
    out.mkdir()
    (os.mkfifo if kind == "fifo" else os.mkdir)(out / name)
    assert_refused(mavguide("log", "--out", str(out)), "log", f"{out / name} is not a regular file")


@pytest.mark.parametrize("where, why", [("file", "cannot create it (File exists)"),
                                        ("file/log", "cannot create it (Not a directory)")])
def test_a_log_folder_on_or_under_a_file_is_one_line_exit_2(tmp_path, where, why):
    (tmp_path / "file").write_text("x")
    assert_refused(mavguide("log", "--out", str(tmp_path / where)), "log", why)


@pytest.fixture
def read_only_mount(tmp_path):
    """A read-only tmpfs (a read-only folder even for root); skipped where mounting is not permitted."""
    yield from mounted_tmpfs(tmp_path / "ro", "size=1m,ro")


@pytest.mark.parametrize("below, why", [("", "not writable"), ("log", "cannot create it (Read-only file system)")])
def test_a_log_folder_on_a_read_only_file_system_is_one_line_exit_2(read_only_mount, below, why):
    assert_refused(mavguide("log", "--out", str(read_only_mount / below)), "log", why)
