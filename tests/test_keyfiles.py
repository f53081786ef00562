"""Key files, as ssh treats them: signing keys and TLS keys read and written by real commands."""
from __future__ import annotations

import os
import resource
import stat
import subprocess

import pytest
from conftest import MAVGUIDE

from mavguide.launcher import child_env
from mavguide.mavlink.signing import SigningKeyError, load_key, write_key

KEY = bytes(range(32))


def private(path, data: bytes | str, mode: int = 0o600):
    """A key file with ``data`` and ``mode``."""
    if isinstance(data, str):
        path.write_text(data)
    else:
        path.write_bytes(data)
    path.chmod(mode)
    return path


def limited_memory() -> None:
    """The child may not grow beyond 2 GiB (a key file read to its end would)."""
    resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))


def run(args: list[str], timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*MAVGUIDE, *args], capture_output=True, text=True, env=child_env(), timeout=timeout,
                          preexec_fn=limited_memory)


def one_line_error(out: subprocess.CompletedProcess, *words: str) -> None:
    assert out.returncode == 2, out.stderr[-2000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], out.stderr[-2000:]
    for word in words:
        assert word in lines[0]


# ---------------------------------------------------------------------- reading signing keys
@pytest.mark.parametrize("mode", [0o644, 0o666, 0o640, 0o604])
def test_a_key_file_others_can_read_is_refused(tmp_path, mode):
    path = private(tmp_path / "key", KEY.hex(), mode)
    with pytest.raises(SigningKeyError, match=f"accessible by others \\(mode {mode:04o}\\)"):
        load_key(path)
    path.chmod(0o600)
    assert load_key(path) == KEY
    path.chmod(0o400)
    assert load_key(path) == KEY


@pytest.mark.parametrize("data", [bytes(32), "00" * 32 + "\n"])
def test_the_null_key_is_refused(tmp_path, data):
    with pytest.raises(SigningKeyError, match="null key"):
        load_key(private(tmp_path / "key", data))


def test_raw_keys_load_and_bad_files_are_clear_errors(tmp_path):
    assert load_key(private(tmp_path / "raw", KEY)) == KEY
    with pytest.raises(SigningKeyError, match="not a signing key"):
        load_key(private(tmp_path / "short", "abcd"))
    with pytest.raises(SigningKeyError, match="larger than"):
        load_key(private(tmp_path / "long", b"a" * 4096))
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


@pytest.mark.integration
@pytest.mark.parametrize("command", [["plant-sim"], ["node"]])
@pytest.mark.parametrize("kind", ["open", "null"])
def test_an_open_or_null_key_is_a_usage_error(tmp_path, command, kind):
    path = private(tmp_path / "key", KEY.hex(), 0o644) if kind == "open" else private(tmp_path / "key", bytes(32))
    one_line_error(run([*command, "--signing-key", str(path)]), "--signing-key")


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["/dev/zero", "fifo", "folder"])
def test_a_key_path_that_is_not_a_regular_file_is_refused_unread(tmp_path, kind):
    """/dev/zero was read until memory ran out, a FIFO waited for a writer forever."""
    if kind == "fifo":
        path = tmp_path / "fifo"
        os.mkfifo(path, 0o600)
    elif kind == "folder":
        path = tmp_path / "folder"
        path.mkdir(mode=0o700)
    else:
        path = kind
    one_line_error(run(["plant-sim", "--signing-key", str(path)], timeout=30), "not a regular file")


# ---------------------------------------------------------------------- writing signing keys
@pytest.mark.integration
def test_keygen_force_replaces_a_symlink_and_never_writes_through_it(tmp_path):
    target = private(tmp_path / "precious", "keep me\n", 0o644)
    link = tmp_path / "key"
    link.symlink_to(target)
    one_line_error(run(["keygen", str(link)]), "exists")
    out = run(["keygen", "--force", str(link)])
    assert out.returncode == 0, out.stderr
    assert target.read_text() == "keep me\n" and stat.S_IMODE(target.stat().st_mode) == 0o644
    assert not link.is_symlink() and stat.S_IMODE(link.stat().st_mode) == 0o600
    assert len(load_key(link)) == 32


def test_write_key_force_leaves_no_old_mode_and_no_temporary_file(tmp_path):
    path = private(tmp_path / "key", "old\n", 0o666)
    write_key(path, overwrite=True)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(load_key(path)) == 32
    assert sorted(p.name for p in tmp_path.iterdir()) == ["key"]
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(SigningKeyError, match="exists"):
        write_key(dangling)
    assert not (tmp_path / "nowhere").exists()


# ---------------------------------------------------------------------- certificates
@pytest.mark.integration
def test_certs_force_writes_private_keys_0600_and_never_through_a_symlink(tmp_path):
    out_dir = tmp_path / "certs"
    first = run(["certs", "--out", str(out_dir), "--names", "node"])
    assert first.returncode == 0, first.stderr
    for name in ("ca", "router", "node"):
        (out_dir / f"{name}.key").chmod(0o644)  # as a copy or an editor may leave them
    precious = private(tmp_path / "precious", "keep me\n", 0o644)
    (out_dir / "node.key").unlink()
    (out_dir / "node.key").symlink_to(precious)
    again = run(["certs", "--out", str(out_dir), "--names", "node", "--force"])
    assert again.returncode == 0, again.stderr
    assert precious.read_text() == "keep me\n"
    for name in ("ca", "router", "node"):
        key = out_dir / f"{name}.key"
        assert not key.is_symlink() and stat.S_IMODE(key.stat().st_mode) == 0o600
        assert b"PRIVATE KEY" in key.read_bytes()
        assert stat.S_IMODE((out_dir / f"{name}.pem").stat().st_mode) == 0o644
    assert not [p.name for p in out_dir.iterdir() if p.name.startswith(".")]


@pytest.mark.integration
@pytest.mark.parametrize("host", ["bad_host", "a..b", "-x.example", "1.2.3.999", "exa mple", "x" * 64 + ".example"])
def test_certs_refuses_a_bad_host_before_writing_anything(tmp_path, host):
    out_dir = tmp_path / "certs"
    one_line_error(run(["certs", "--out", str(out_dir), "--hosts", f"localhost,{host}"]), "host")
    assert not out_dir.exists() or not list(out_dir.iterdir())


@pytest.mark.integration
def test_certs_writes_an_internationalised_host_as_its_a_label(tmp_path):
    from cryptography import x509

    out_dir = tmp_path / "certs"
    out = run(["certs", "--out", str(out_dir), "--hosts", "röuter.example,127.0.0.1"])
    assert out.returncode == 0, out.stderr
    cert = x509.load_pem_x509_certificate((out_dir / "router.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.DNSName) == ["xn--ruter-jua.example"]
    assert [str(ip) for ip in names.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]


# ---------------------------------------------------------------------- TLS keys named in a Zenoh config
@pytest.mark.integration
@pytest.mark.parametrize("kind", ["open", "fifo"])
def test_a_zenoh_tls_private_key_others_can_read_is_refused(tmp_path, kind):
    """The router's config names its private key (Zenoh reads it): a key others can read, or a
    FIFO in its place, is a one-line error before any session is opened."""
    from conftest import ROOT

    from mavguide.launcher import free_port

    text = (ROOT / "docs" / "zenoh-tls" / "router.json5").read_text()
    (tmp_path / "router.json5").write_text(text.replace("127.0.0.1:7447", f"127.0.0.1:{free_port()}"))
    made = subprocess.run([*MAVGUIDE, "certs", "--out", "certs"], cwd=tmp_path, env=child_env(),
                          capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    key = tmp_path / "certs" / "router.key"
    if kind == "open":
        key.chmod(0o644)
    else:
        key.unlink()
        os.mkfifo(key, 0o600)
    out = subprocess.run([*MAVGUIDE, "router", "--zenoh-config", "router.json5"], cwd=tmp_path, env=child_env(),
                         capture_output=True, text=True, timeout=30)
    one_line_error(out, "listen_private_key", "certs/router.key")
