"""``mavguide certs``: a private CA and certificates for Zenoh's TLS/mTLS telemetry transport."""
from __future__ import annotations

from mavguide.cli.common import ArgumentParser, fail

PROG = "mavguide certs"


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Write a private certificate authority (ca.pem, ca.key) and one "
                                              "certificate and key per party for Zenoh TLS/mTLS endpoints. A "
                                              "client certificate's common name is its party's name, which the "
                                              "router's ACL matches (cert_common_names).")
    p.add_argument("--out", required=True, help="folder to write into (keys get mode 0600)")
    p.add_argument("--names", type=_names, default=["node", "logger"],
                   help="comma-separated client parties (default: node,logger)")
    p.add_argument("--router", default="router", help="the router's certificate name (default: router)")
    p.add_argument("--hosts", type=_names, default=["127.0.0.1", "localhost"],
                   help="names and addresses clients dial the router by: IP addresses or DNS names, an "
                        "internationalised name written as its IDNA A-label (default: 127.0.0.1,localhost)")
    p.add_argument("--days", type=int, default=365, help="validity in days (default: 365)")
    p.add_argument("--force", action="store_true",
                   help="replace existing files (with new ones: keys 0600, symbolic links replaced, not followed)")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from mavguide.certificates import CertificateError, write_certificates

    try:
        issued = write_certificates(args.out, args.names, args.hosts, days=args.days, router=args.router,
                                    overwrite=args.force)
    except CertificateError as exc:
        return fail(PROG, str(exc))
    parties = ", ".join(issued.certificates)
    print(f"wrote a CA ({issued.ca_certificate}) and certificates for {parties} to {args.out} "
          "(keep the .key files secret; ca.key signs new parties)")
    return 0
