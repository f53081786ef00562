"""The one launcher of child processes: this code on the child's path, its output in log files, its stop."""
from __future__ import annotations

import signal
import sys
import time

from mavguide import launcher

IGNORES_TERM = ("import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                "print('ready', flush=True); time.sleep(60)")


def test_a_child_runs_this_code_from_any_folder_and_its_output_goes_to_the_log_files(tmp_path):
    out, err = tmp_path / "out.log", tmp_path / "err.log"
    proc = launcher.start([sys.executable, "-c", "import sys, mavguide; print(mavguide.__file__); "
                           "print('to stderr', file=sys.stderr)"], stdout=out, stderr=err, cwd=tmp_path)
    assert proc.wait(60) == 0
    assert out.read_text().strip() == str(launcher.IMPORT_ROOT / "mavguide" / "__init__.py")
    assert err.read_text() == "to stderr\n"


def test_stop_ends_on_the_signal_and_kills_a_child_that_ignores_it(tmp_path):
    polite = launcher.start(launcher.mavguide_command("plant-sim", "--help"), stdout=tmp_path / "help.out")
    stubborn = launcher.start([sys.executable, "-c", IGNORES_TERM], stdout=tmp_path / "ready")
    try:
        deadline = time.monotonic() + 30
        while "ready" not in (tmp_path / "ready").read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert polite.wait(60) == 0 and "--offboard" in (tmp_path / "help.out").read_text()
        start = time.monotonic()
        assert launcher.stop(polite, stubborn, timeout=0.5) is False
        assert 0.5 <= time.monotonic() - start < 5 and stubborn.returncode == -signal.SIGKILL
    finally:
        stubborn.kill()
        stubborn.wait()
    sleeper = launcher.start([sys.executable, "-c", "import time; time.sleep(60)"])
    assert launcher.stop(sleeper, signum=signal.SIGINT, timeout=10) is True and sleeper.returncode != 0


def test_free_ports_are_free_to_bind():
    import socket

    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", launcher.free_port(kind)))
