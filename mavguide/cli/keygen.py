"""``mavguide keygen FILE``: a new MAVLink 2 signing key (64 hex digits, readable by its owner only)."""
from __future__ import annotations

from mavguide.cli.common import ArgumentParser, fail

PROG = "mavguide keygen"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Write a new 32-byte MAVLink 2 signing key (mode 0600). Give the "
                                              "same file to plant-sim, node and bridge as --signing-key.")
    p.add_argument("file", help="where to write the key")
    p.add_argument("--force", action="store_true",
                   help="replace an existing file (with a new 0600 file; a symbolic link is replaced, not followed)")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from mavguide.mavlink.signing import SigningKeyError, write_key

    try:
        write_key(args.file, overwrite=args.force)
    except SigningKeyError as exc:
        return fail(PROG, str(exc))
    print(f"wrote a signing key to {args.file} (keep it secret; mode 0600)")
    return 0
