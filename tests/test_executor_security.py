"""Who can use the Dask executor: the embedded cluster's credential, its listening sockets, and the
``--scheduler`` checks (plain TCP off loopback, a port that is not Dask, a TLS scheduler).

Every socket is on loopback; the one address off loopback (tcp://10.255.255.1) is refused before any
connection, which an audit hook in the command's process checks.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import distributed  # noqa: F401  (imported before a clock starts: the timeout is the wait for an answer)
import psutil
import pytest

import mavguide.campaign  # noqa: F401  (imported before a clock starts, as above)
from mavguide.certificates import write_certificates
from mavguide.cli import campaign, experiment
from mavguide.executor import CONNECT_TIMEOUT, ExecutorError, TlsFiles, remote
from mavguide.launcher import child_env, free_port

LOW = {"r0_low": [-50, -50, 300], "r0_high": [50, 50, 320], "v0_low": [-5, -5, -40], "v0_high": [5, 5, -30]}
DASK = str(Path(sys.executable).with_name("dask"))
NOBODY = 65534
RUNS = 3  # enough to outlast the attack

# Another user's process (uid 65534 when the tests run as root): it imports Dask as the interpreter's
# owner can, drops to that uid, then tries every listening port of the campaign as a scheduler, plain
# and with a TLS credential of its own; where it gets in, it reads the secret file on the scheduler and
# on the workers.
ATTACKER = r"""
import json, os, sys, threading
from distributed import Client, Security
import distributed.comm.tcp, distributed.protocol, cryptography.hazmat.primitives.asymmetric.rsa
foreign = Security.temporary()
if os.getuid() == 0:
    os.setgroups([]); os.setgid(NOBODY); os.setuid(NOBODY)
path, ports = sys.argv[1], sys.argv[2:]
def read():
    with open(path) as f:
        return f.read()
def attempt(address, security, result):
    try:
        with Client(address, security=security, timeout=3) as client:
            result["scheduler"] = client.run_on_scheduler(read)
            result["workers"] = list(client.run(read).values())
        result["ok"] = True
    except Exception as exc:
        result["error"] = f"{type(exc).__name__}: {str(exc)[:120]}"
for port in ports:
    for how, address, security in (("plain", f"tcp://127.0.0.1:{port}", None),
                                   ("foreign TLS", f"tls://127.0.0.1:{port}", foreign)):
        result = {"uid": os.getuid(), "port": port, "how": how, "ok": False, "error": "no answer in 10 s"}
        thread = threading.Thread(target=attempt, args=(address, security, result), daemon=True)
        thread.start()
        thread.join(10)
        print(json.dumps(result), flush=True)
os._exit(0)
""".replace("NOBODY", str(NOBODY))


def listening(pid: int) -> list[tuple[str, int]]:
    """The TCP addresses the process ``pid`` and its descendants listen on."""
    found = []
    try:
        root = psutil.Process(pid)
        tree = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []
    for proc in tree:
        try:
            found += [(c.laddr.ip, c.laddr.port) for c in proc.net_connections("tcp") if c.status == psutil.CONN_LISTEN]
        except psutil.NoSuchProcess:
            continue
    return found


def http_answer(port: int) -> bytes:
    """What the port answers to an HTTP request (the first bytes; b"" if it closes or stays silent)."""
    with socket.create_connection(("127.0.0.1", port), timeout=3) as s:
        s.sendall(b"GET /info/main/workers.html HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
        try:
            return s.recv(64)
        except (TimeoutError, ConnectionResetError):
            return b""


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.slow
@pytest.mark.integration
def test_during_a_campaign_no_client_without_its_credential_gets_in_and_nothing_serves_http(tmp_path):
    secret = tmp_path / "secret"
    secret.write_text("the campaign user's secret")
    secret.chmod(0o600)
    disp = tmp_path / "low.json"
    disp.write_text(json.dumps(LOW))
    out = tmp_path / "c"
    camp = subprocess.Popen([sys.executable, "-m", "mavguide", "campaign", "--runs", str(RUNS), "--workers", "1",
                             "--out", str(out), "--dispersions", str(disp)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
    try:
        # The scheduler and the nanny listen in the command's process, the worker in its child.
        deadline = time.monotonic() + 120
        ports = listening(camp.pid)
        while len(ports) < 3:
            assert camp.poll() is None and time.monotonic() < deadline, f"no cluster: {ports}"
            time.sleep(0.2)
            ports = listening(camp.pid)
        time.sleep(1.0)
        ports = listening(camp.pid)
        numbers = sorted({port for _, port in ports})
        answers = {port: http_answer(port) for port in numbers}
        results = attack(secret, numbers)
        assert camp.poll() is None, f"the campaign ended before the attack did: {camp.communicate()[1]}"
        _, err = camp.communicate(timeout=300)
    finally:
        stop(camp)
    # Only the TLS comm ports listen, on loopback: no HTTP server, none on 8787.
    assert all(ip == "127.0.0.1" for ip, _ in ports), ports
    assert 8787 not in numbers
    assert not [port for port, answer in answers.items() if answer.startswith(b"HTTP/")], answers
    assert not [r for r in results if r["ok"]], results
    # Refused by the handshake, not by the attacker's own limits as another user.
    assert not [r for r in results if any(e in r["error"] for e in ("Permission", "Import", "NotFound"))], results
    if os.getuid() == 0:
        assert {r["uid"] for r in results} == {NOBODY}
    # The cluster served every run (whether each landed is the flight's business: 1 if one did not).
    assert camp.returncode in (0, 1), err
    assert f"{RUNS} runs to fly on the embedded cluster (1 worker(s))" in err
    assert len((out / "results.csv").read_text().splitlines()) == 1 + RUNS


def attack(secret: Path, ports: list[int]) -> list[dict]:
    """The attacker's result for each port and way in."""
    env = {**child_env(), "HOME": "/tmp"}
    proc = subprocess.run([sys.executable, "-c", ATTACKER, str(secret), *map(str, ports)], cwd="/",
                          capture_output=True, text=True, env=env, timeout=240)
    results = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(results) == 2 * len(ports), proc.stdout + proc.stderr
    return results


@pytest.mark.integration
def test_the_embedded_cluster_admits_no_client_without_its_credential(tmp_path):
    """The embedded cluster itself (``open_client``), attacked while it runs a task."""
    from mavguide.executor import open_client

    secret = tmp_path / "secret"
    secret.write_text("the campaign user's secret")
    secret.chmod(0o600)
    before = set(listening(os.getpid()))
    with open_client(None, 1) as client:
        assert client.submit(sum, [1, 2]).result() == 3
        ports = [port for ip, port in set(listening(os.getpid())) - before]
        results = attack(secret, ports)
        answers = {port: http_answer(port) for port in ports}
        assert client.submit(sum, [3, 4]).result() == 7
    assert len(ports) >= 3  # the scheduler, the nanny, the worker
    assert not [r for r in results if r["ok"]], results
    assert not [r for r in results if any(e in r["error"] for e in ("Permission", "Import", "NotFound"))], results
    if os.getuid() == 0:
        assert {r["uid"] for r in results} == {NOBODY}
    assert 8787 not in ports
    assert not [port for port, answer in answers.items() if answer.startswith(b"HTTP/")], answers


class Listener:
    """A TCP port that is not Dask's: it accepts and stays silent, or answers with ``garbage``."""

    def __init__(self, garbage: bytes = b"") -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.garbage = garbage
        self.conns: list[socket.socket] = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.garbage:
                try:
                    conn.sendall(self.garbage)
                except OSError:
                    pass

    def close(self) -> None:
        self.sock.close()
        for conn in self.conns:
            conn.close()
        self.thread.join(5)


@pytest.fixture
def certs(tmp_path) -> dict[str, tuple[str, str]]:
    """A CA with certificates for a scheduler, a worker and a client; a second CA's client."""
    issued = write_certificates(tmp_path / "pki", ["worker", "client"], ["127.0.0.1"], router="scheduler")
    other = write_certificates(tmp_path / "other", ["client"], ["127.0.0.1"], router="scheduler")
    files = {name: (str(c), str(k)) for name, (c, k) in issued.certificates.items()}
    files["ca"] = (str(issued.ca_certificate), "")
    files["other client"] = tuple(map(str, other.certificates["client"]))  # type: ignore[assignment]
    files["other ca"] = (str(other.ca_certificate), "")
    return files


def tls_flags(certs, client: str = "client", ca: str = "ca") -> list[str]:
    return ["--tls-ca-file", certs[ca][0], "--tls-cert", certs[client][0], "--tls-key", certs[client][1]]


@pytest.mark.parametrize("garbage, scheme", [
    (b"", "tcp"),
    (b"HTTP/1.1 400 Bad Request\r\n\r\n" * 50, "tcp"),
    (b"\x10\x00\x00\x00\x00\x00\x00\x00" + b"\xff" * 64, "tcp"),
    (b"HTTP/1.1 400 Bad Request\r\n\r\n" * 50, "tls"),
])
def test_a_port_that_is_not_a_dask_scheduler_is_refused_within_the_timeout(garbage, scheme, certs, tmp_path,
                                                                            capsys):
    listener = Listener(garbage)
    address = f"{scheme}://127.0.0.1:{listener.port}"
    flags = tls_flags(certs) if scheme == "tls" else []
    try:
        start = time.monotonic()
        code = campaign.main(["--out", str(tmp_path / "o"), "--runs", "1", "--scheduler", address, *flags])
        elapsed = time.monotonic() - start
    finally:
        listener.close()
    err = capsys.readouterr().err
    assert code == 2, err
    assert elapsed < CONNECT_TIMEOUT + 1.0, elapsed
    assert err.startswith("mavguide campaign: error: ") and address in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


GUARD = r"""
import ipaddress, sys
attempts = []
def guard(event, args):
    if event in ("socket.connect", "socket.sendto", "socket.sendmsg", "socket.getaddrinfo"):
        host = args[1][0] if event == "socket.connect" and isinstance(args[1], tuple) else args[0] if \
            event == "socket.getaddrinfo" else None
        if isinstance(host, str) and host not in ("localhost",) and not host.startswith("/"):
            try:
                loopback = ipaddress.ip_address(host).is_loopback
            except ValueError:
                loopback = False
            if not loopback:
                attempts.append((event, host))
                sys.stderr.write(f"GUARD: {event} {host}\n")
                raise PermissionError(f"the test forbids {event} to {host}")
sys.addaudithook(guard)
from mavguide.cli.campaign import main
code = main(sys.argv[1:])
sys.exit(code if not attempts else 99)
"""


@pytest.mark.parametrize("address", ["tcp://10.255.255.1:8786", "ws://10.255.255.1:8786", "tcp://scheduler.example:8786"])
def test_plain_tcp_off_loopback_is_refused_before_any_connection(address, tmp_path):
    proc = subprocess.run([sys.executable, "-c", GUARD, "--out", str(tmp_path / "o"), "--runs", "1",
                           "--scheduler", address], capture_output=True, text=True, env=child_env(), timeout=60)
    assert "GUARD" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(f"mavguide campaign: error: {address} is plain TCP off loopback: "), proc.stderr
    assert "--insecure" in proc.stderr and proc.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_the_scheduler_policy_without_a_connection():
    assert remote("tcp://10.255.255.1:8786", insecure=True).address == "tcp://10.255.255.1:8786"
    for address in ("tcp://127.0.0.1:8786", "tcp://127.8.9.1:8786", "tcp://localhost:8786", "tcp://[::1]:8786"):
        assert remote(address).tls is None
    with pytest.raises(ExecutorError, match="plain TCP off loopback"):
        remote("tcp://[2001:db8::1]:8786")


@pytest.mark.parametrize("args, message", [
    (["--scheduler", "tls://127.0.0.1:8786"], "tls://127.0.0.1:8786 needs --tls-ca-file and --tls-cert"),
    (["--tls-cert", "c.pem"], "--tls-ca-file, --tls-cert, --tls-key and --insecure go with --scheduler"),
    (["--insecure"], "--tls-ca-file, --tls-cert, --tls-key and --insecure go with --scheduler"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--tls-ca-file", "ca.pem"],
     "--tls-ca-file, --tls-cert and --tls-key are for a tls:// scheduler, not tcp://127.0.0.1:8786"),
    (["--scheduler", "tls://127.0.0.1:8786", "--tls-ca-file", "/nonexistent/ca.pem", "--tls-cert", "/nonexistent/c"],
     "the TLS files for tls://127.0.0.1:8786 cannot be used: No such file or directory"),
])
@pytest.mark.parametrize("command", [campaign, experiment])
def test_bad_tls_flags_are_one_line_and_exit_2(command, args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop_:
        command.main(["--out", str(tmp_path / "o"), "--runs", "1", *args])
    err = capsys.readouterr().err
    assert stop_.value.code == 2
    assert err.startswith(f"{command.PROG}: error: {message}") and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_the_tls_files_must_hold_a_key_and_a_certificate(certs):
    with pytest.raises(ExecutorError, match="cannot be used"):
        remote("tls://127.0.0.1:8786", TlsFiles(certs["ca"][0], certs["ca"][0], certs["client"][1]))
    assert remote("tls://127.0.0.1:8786", TlsFiles(certs["ca"][0], *certs["client"])).tls is not None


def start_tls_cluster(certs, tmp_path) -> tuple[str, list[subprocess.Popen]]:
    port = free_port(socket.SOCK_STREAM)
    address = f"tls://127.0.0.1:{port}"
    logs = [open(tmp_path / f"{name}.log", "w") for name in ("scheduler", "worker")]
    ca = ["--tls-ca-file", certs["ca"][0]]
    procs = [subprocess.Popen([DASK, "scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", *ca, "--tls-cert", certs["scheduler"][0],
                               "--tls-key", certs["scheduler"][1]], stdout=logs[0], stderr=subprocess.STDOUT,
                              env=child_env())]
    deadline = time.monotonic() + 60
    while socket.socket().connect_ex(("127.0.0.1", port)) != 0:
        assert procs[0].poll() is None and time.monotonic() < deadline, "no scheduler"
        time.sleep(0.2)
    procs.append(subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-dashboard", "--host",
                                   "127.0.0.1", *ca, "--tls-cert", certs["worker"][0], "--tls-key",
                                   certs["worker"][1]], stdout=logs[1], stderr=subprocess.STDOUT, env=child_env()))
    for log in logs:
        log.close()
    return address, procs


@pytest.mark.slow
@pytest.mark.integration
def test_a_campaign_on_a_tls_scheduler_with_its_files(certs, tmp_path, capsys):
    disp = tmp_path / "low.json"
    disp.write_text(json.dumps(LOW))
    address, procs = start_tls_cluster(certs, tmp_path)
    try:
        # A client of another CA is refused in one line, within the timeout.
        start = time.monotonic()
        code = campaign.main(["--out", str(tmp_path / "x"), "--runs", "1", "--scheduler", address,
                              *tls_flags(certs, "other client", "other ca")])
        err = capsys.readouterr().err
        assert code == 2 and time.monotonic() - start < CONNECT_TIMEOUT + 1.0, err
        assert err.startswith(f"mavguide campaign: error: {address} is not a Dask scheduler this client can use: ")
        assert err.count("\n") == 1 and not (tmp_path / "x").exists()
        # With the fleet's files the runs fly there.
        out = tmp_path / "c"
        proc = subprocess.run([sys.executable, "-m", "mavguide", "campaign", "--runs", "1", "--out", str(out),
                               "--dispersions", str(disp), "--scheduler", address, *tls_flags(certs)],
                              capture_output=True, text=True, env=child_env(), timeout=300)
    finally:
        for proc_ in reversed(procs):
            stop(proc_)
    assert proc.returncode == 0, proc.stderr + (tmp_path / "worker.log").read_text()[-2000:]
    assert f"1 runs to fly on the Dask cluster at {address} (1 worker(s))" in proc.stderr
