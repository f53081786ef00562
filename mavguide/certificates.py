"""TLS certificates (``mavguide certs``): one private CA, one certificate per party.

For the telemetry's Zenoh TLS and mTLS transports and the campaign's Dask cluster over ``tls://``
alike (``docs/telemetry.md``, ``docs/campaign.md``); :func:`loopback_certificate` serves a TLS hop
inside one process (the live Foxglove server behind its Origin gate).

A small fleet's operator is its own certificate authority (the case Zenoh's TLS
guide serves with minica): :func:`write_certificates` makes a CA, a server
certificate for the router (or the Dask scheduler: its host names and addresses as subject
alternative names, which clients verify), and a client certificate per party whose common
name is what the router's access-control subjects match (``cert_common_names``).
Keys are ECDSA P-256, which Zenoh's TLS library (rustls) accepts everywhere.
Private keys are written readable by their owner only, each file through a fresh file
renamed into place (:func:`mavguide.keyfiles.write_file`: ``--force`` leaves no old mode
behind and never writes through a symbolic link). The router's host names are checked
before anything is written: IP addresses, or DNS names (internationalised names are
written as their IDNA A-labels, ``xn--...``, which is what a certificate holds).
"""
from __future__ import annotations

import datetime
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from mavguide.keyfiles import KeyFileError, write_file

__all__ = ["CertificateError", "Issued", "loopback_certificate", "write_certificates"]

#: A party's name becomes a file name and a certificate common name.
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
CA_NAME = "ca"
#: One label of a DNS name (letters, digits, hyphens inside; RFC 1123), and a name's longest length.
DNS_LABEL = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?$")
MAX_DNS_NAME = 253


class CertificateError(ValueError):
    """Certificates that cannot be written (bad name, existing file, unwritable folder)."""


@dataclass(frozen=True)
class Issued:
    """The files written: the CA's certificate and each party's certificate and key."""

    ca_certificate: Path
    ca_key: Path
    certificates: dict[str, tuple[Path, Path]]  # name -> (certificate, key)


def host_name(host: str) -> x509.GeneralName:
    """The subject alternative name of a host: an IP address, or a DNS name in ASCII (IDNA)."""
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        pass
    try:
        ascii_name = host.encode("idna").decode("ascii").rstrip(".")
    except UnicodeError:
        ascii_name = ""
    labels = ascii_name.split(".")
    if not ascii_name or len(ascii_name) > MAX_DNS_NAME or not all(DNS_LABEL.match(label) for label in labels) \
            or labels[-1].isdigit():
        raise CertificateError(f"host {host!r} is neither an IP address nor a DNS name "
                               "(letters, digits and '-' in dot-separated labels)")
    return x509.DNSName(ascii_name)


def _issue(common_name: str, issuer: tuple[x509.Name, ec.EllipticCurvePrivateKey] | None, days: int,
           hosts: list[str] | None = None) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A certificate signed by ``issuer`` (self-signed CA when None); server usage when ``hosts``."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    issuer_name, issuer_key = issuer if issuer else (subject, key)
    builder = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer_name)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5))
               .not_valid_after(now + datetime.timedelta(days=days)))
    is_ca = issuer is None
    builder = builder.add_extension(x509.BasicConstraints(ca=is_ca, path_length=0 if is_ca else None), critical=True)
    if is_ca:
        builder = builder.add_extension(x509.KeyUsage(
            digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
            key_encipherment=False, data_encipherment=False, key_agreement=False, encipher_only=False,
            decipher_only=False), critical=True)
    else:
        # Every party gets both usages: a Zenoh peer may be the listening or the connecting side.
        builder = builder.add_extension(x509.ExtendedKeyUsage(
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        alt = [host_name(host) for host in hosts or [common_name]]
        builder = builder.add_extension(x509.SubjectAlternativeName(alt), critical=False)
    return builder.sign(issuer_key, hashes.SHA256()), key


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _save(out: Path, name: str, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey,
          overwrite: bool) -> tuple[Path, Path]:
    """Write ``NAME.pem`` and the private ``NAME.key``; their paths."""
    paths = (out / f"{name}.pem", out / f"{name}.key")
    try:
        write_file(paths[0], _pem(cert), mode=0o644, overwrite=overwrite)
        write_file(paths[1], _key_pem(key), mode=0o600, overwrite=overwrite)
    except KeyFileError as exc:
        raise CertificateError(str(exc)) from None
    return paths


def write_certificates(folder: str | Path, names: list[str], hosts: list[str], *, days: int = 365,
                       router: str = "router", overwrite: bool = False) -> Issued:
    """Write ``ca.pem``/``ca.key`` and ``NAME.pem``/``NAME.key`` for ``router`` and each of ``names``.

    The router's certificate names ``hosts`` (what clients dial, e.g. ``127.0.0.1``);
    the others name their party, which is the common name an ACL subject matches.
    """
    parties = [router, *names]
    for name in parties:
        if not NAME_PATTERN.match(name) or name == CA_NAME:
            raise CertificateError(f"certificate name {name!r}: use letters, digits, '_', '.', '-' (not 'ca')")
    if len(set(parties)) != len(parties):
        raise CertificateError(f"certificate names repeat: {', '.join(parties)}")
    if not hosts:
        raise CertificateError("the router needs at least one host name or address")
    for host in hosts:
        host_name(host)  # every host checked before anything is written
    if not 1 <= days <= 3650:
        raise CertificateError(f"days must be 1 to 3650, not {days}")
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CertificateError(f"cannot create {out}: {exc.strerror}") from None
    if not overwrite:
        existing = [p.name for name in [CA_NAME, *parties] for p in (out / f"{name}.pem", out / f"{name}.key")
                    if os.path.lexists(p)]
        if existing:
            raise CertificateError(f"{out} already has {', '.join(existing)} (use --force to replace them)")
    ca_cert, ca_key = _issue("mavguide telemetry CA", None, days)
    ca = _save(out, CA_NAME, ca_cert, ca_key, overwrite)
    certificates = {name: _save(out, name, *_issue(name, (ca_cert.subject, ca_key), days,
                                                    hosts if name == router else None), overwrite)
                    for name in parties}
    return Issued(ca[0], ca[1], certificates)


def loopback_certificate() -> tuple[bytes, bytes, bytes]:
    """A throwaway CA and a server certificate for 127.0.0.1 signed by it, valid one day, in memory:
    (CA certificate, server certificate, server key in PKCS#8), PEM. For a TLS hop inside one process."""
    ca_cert, ca_key = _issue("mavguide loopback", None, 1)
    cert, key = _issue("127.0.0.1", (ca_cert.subject, ca_key), 1, hosts=["127.0.0.1"])
    return _pem(ca_cert), _pem(cert), _key_pem(key)
