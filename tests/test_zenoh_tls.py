"""Encrypted, mutually authenticated telemetry: docs/zenoh-tls on a real router and logger.

The router listens on a TLS endpoint only and requires client certificates from
the fleet's CA (``mavguide certs``); its ACL names parties by certificate common
name. A certificate from another CA (even one that calls itself ``node``) and a
plain-TCP client do not connect; a valid certificate without a policy (``guest``)
connects but cannot write under ``mavguide/rocket1/**``; the ``node`` party's
samples are all logged.
"""
from __future__ import annotations

import json
import os
import stat
import subprocess
from pathlib import Path

import pytest
import zenoh
from conftest import MAVGUIDE
from cryptography import x509
from guarded import assert_only_the_node, attack

from mavguide.certificates import CertificateError, write_certificates
from mavguide.launcher import child_env, free_port

TLS = Path(__file__).resolve().parents[1] / "docs" / "zenoh-tls"


def configs(tmp_path: Path, port: int) -> dict[str, Path]:
    """The shipped files on the test's own port, with certificates made by ``mavguide certs``."""
    for name in ("router", "node", "logger"):
        text = (TLS / f"{name}.json5").read_text().replace("127.0.0.1:7447", f"127.0.0.1:{port}")
        (tmp_path / f"{name}.json5").write_text(text)
    run = subprocess.run([*MAVGUIDE, "certs", "--out", "certs", "--names", "node,logger,guest"], cwd=tmp_path,
                         env=child_env(), capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    write_certificates(tmp_path / "rogue", ["node"], ["127.0.0.1"])  # another CA's "node"
    node = json.loads((tmp_path / "node.json5").read_text())
    node["connect"]["timeout_ms"] = 2000
    out = {name: tmp_path / f"{name}.json5" for name in ("router", "node", "logger")}
    for party, cert, ca in (("guest", "certs/guest", "certs/ca.pem"), ("rogue", "rogue/node", "certs/ca.pem")):
        cfg = json.loads(json.dumps(node))
        cfg["transport"]["link"]["tls"].update(connect_certificate=f"{cert}.pem", connect_private_key=f"{cert}.key",
                                               root_ca_certificate=ca)
        out[party] = tmp_path / f"{party}.json5"
        out[party].write_text(json.dumps(cfg))
    plain = json.loads(json.dumps(node))
    plain["connect"]["endpoints"] = [f"tcp/127.0.0.1:{port}"]
    del plain["transport"]
    out["plain"] = tmp_path / "plain.json5"
    out["plain"].write_text(json.dumps(plain))
    return out


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_only_the_fleets_certified_publisher_is_logged(tmp_path, monkeypatch):
    files = configs(tmp_path, free_port())
    monkeypatch.chdir(tmp_path)  # the configs name their certificates relative to their folder, as for a user

    def strangers_do_not_connect():
        for stranger in ("rogue", "plain"):
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh.Config.from_file(str(files[stranger])))

    result = attack(files["router"], files["logger"], files["node"], files["guest"], tmp_path / "log", tmp_path,
                    before_guest=strangers_do_not_connect)
    assert_only_the_node(result)


def test_certificates_chain_to_the_ca_and_name_their_party(tmp_path):
    issued = write_certificates(tmp_path, ["node", "logger"], ["127.0.0.1", "router.local"], days=30)
    ca = x509.load_pem_x509_certificate(issued.ca_certificate.read_bytes())
    for name, (cert_path, key_path) in issued.certificates.items():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        cert.verify_directly_issued_by(ca)  # raises if the signature or issuer is wrong
        common_name = cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value
        assert common_name == name
        assert stat.S_IMODE(os.stat(key_path).st_mode) == 0o600
        days = (cert.not_valid_after_utc - cert.not_valid_before_utc).days
        assert 29 <= days <= 30
    router = x509.load_pem_x509_certificate(issued.certificates["router"][0].read_bytes())
    alt = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(ip) for ip in alt.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    assert alt.get_values_for_type(x509.DNSName) == ["router.local"]
    assert stat.S_IMODE(os.stat(issued.ca_key).st_mode) == 0o600


@pytest.mark.parametrize("kwargs, match", [
    ({"names": ["ca"]}, "not 'ca'"),
    ({"names": ["a/b"]}, "certificate name 'a/b'"),
    ({"names": ["router"]}, "names repeat"),
    ({"hosts": []}, "at least one host"),
    ({"days": 0}, "days must be 1 to 3650"),
])
def test_bad_certificate_requests_are_refused(tmp_path, kwargs, match):
    args = {"names": ["node"], "hosts": ["127.0.0.1"], **kwargs}
    with pytest.raises(CertificateError, match=match):
        write_certificates(tmp_path, args["names"], args["hosts"], days=args.get("days", 365))
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_certs_cli_refuses_to_overwrite_and_says_why(tmp_path):
    first = subprocess.run([*MAVGUIDE, "certs", "--out", str(tmp_path)], env=child_env(), capture_output=True,
                           text=True, timeout=60)
    assert first.returncode == 0, first.stderr
    before = (tmp_path / "ca.key").read_bytes()
    again = subprocess.run([*MAVGUIDE, "certs", "--out", str(tmp_path)], env=child_env(), capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 2
    assert "already has ca.pem" in again.stderr and "Traceback" not in again.stderr
    assert (tmp_path / "ca.key").read_bytes() == before
    forced = subprocess.run([*MAVGUIDE, "certs", "--out", str(tmp_path), "--force"], env=child_env(),
                            capture_output=True, text=True, timeout=60)
    assert forced.returncode == 0 and (tmp_path / "ca.key").read_bytes() != before
