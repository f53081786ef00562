"""One command-line convention for every ``mavguide`` command.

- errors are one line, ``mavguide <cmd>: error: <message>``, exit code 2;
- every MAVLink endpoint is ``--mavlink URL`` (a pymavlink connection string);
- every Zenoh option is ``--zenoh-mode``, ``--zenoh-connect``, ``--zenoh-listen``,
  ``--zenoh-config``, spelled the same in every command;
- numbers are checked where they are parsed: finite, in range, and no bigger than
  the field or the memory that will hold them.
"""
from __future__ import annotations

import argparse
import math
import signal
import socket
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from mavguide.jsonfile import MAX_JSON_BYTES, MAX_JSON_DEPTH, JsonFileError, read_json

__all__ = [
    "signing_key",
    "ArgumentParser", "UsageError", "finite_float", "positive_float", "nonnegative_float",
    "float_range", "int_range", "seed_type", "host_port", "fail", "add_mavlink_argument", "add_zenoh_arguments",
    "zenoh_settings", "add_wind_model_argument", "read_json_file", "install_stop_handlers", "MAX_JSON_BYTES",
    "MAX_JSON_DEPTH",
]

#: Largest seed: numpy accepts any non-negative integer, the files that record it want 64 bits.
MAX_SEED = 2**63 - 1


class UsageError(Exception):
    """A bad command line or input file: reported in one line, exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line ``prog: error: message`` and exit code 2 on bad input."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def finite_float(text: str) -> float:
    """argparse type: a finite float (rejects 'nan' and 'inf' as well as non-numbers)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def float_range(low: float | None = None, high: float | None = None, *,
                open_low: bool = False) -> Callable[[str], float]:
    """argparse type: a finite float in ``[low, high]`` (``(low, high]`` if ``open_low``)."""

    def parse(text: str) -> float:
        value = finite_float(text)
        below = low is not None and (value < low or (open_low and value == low))
        if (below or (high is not None and value > high)) and low is not None and high is not None:
            raise argparse.ArgumentTypeError(f"must be in {'(' if open_low else '['}{low:g}, {high:g}]: {text!r}")
        if below:
            raise argparse.ArgumentTypeError(f"must be {'>' if open_low else '>='} {low:g}: {text!r}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high:g}: {text!r}")
        return value

    return parse


positive_float = float_range(0.0, open_low=True)
nonnegative_float = float_range(0.0)


def int_range(low: int, high: int) -> Callable[[str], int]:
    """argparse type: an integer in ``[low, high]`` (``1e3`` is refused: sizes are counted)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}: {text!r}")
        if value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high}: {text!r}")
        return value

    return parse


seed_type = int_range(0, MAX_SEED)


def host_port(text: str, allow_zero: bool = False) -> tuple[str, int]:
    """argparse type: ``HOST:PORT`` -> ``(ip, port)``, resolved once (port 0: an ephemeral port to bind)."""
    host, sep, port = text.rpartition(":")
    lowest = 0 if allow_zero else 1
    if not sep or not host or not port.isdigit() or not lowest <= int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    try:
        info = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    except OSError:
        raise argparse.ArgumentTypeError(f"cannot resolve host {host!r}") from None
    return str(info[0][4][0]), int(port)  # AF_INET: the address is an IP string


def fail(prog: str, message: str, code: int = 2) -> int:
    """Print ``prog: error: message`` on stderr and return the exit code."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return code


def add_mavlink_argument(parser: argparse.ArgumentParser, default: str | None,
                         what: str = "the vehicle's MAVLink link") -> None:
    """``--mavlink URL``: the command's MAVLink endpoint (required when ``default`` is None)."""
    parser.add_argument("--mavlink", metavar="URL", default=default, required=default is None,
                        help=f"{what}: pymavlink connection string, e.g. udpin:0.0.0.0:14540"
                             + (" (default %(default)s)" if default else ""))


def add_zenoh_arguments(parser: argparse.ArgumentParser, modes: tuple[str, ...] = ("peer", "client", "router"),
                        what: str = "") -> argparse._ArgumentGroup:
    """``--zenoh-config``, ``--zenoh-mode``, ``--zenoh-connect`` and ``--zenoh-listen``."""
    group = parser.add_argument_group("zenoh" + (f" ({what})" if what else ""))
    group.add_argument("--zenoh-config", metavar="FILE",
                       help="zenoh json5 config file (default: loopback peers, no configuration)")
    group.add_argument("--zenoh-mode", choices=modes, help="zenoh mode (overrides the file)")
    group.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[],
                       help="endpoint to connect to, e.g. tcp/10.0.0.5:7447 (repeatable)")
    group.add_argument("--zenoh-listen", metavar="ENDPOINT", action="append", default=[],
                       help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    return group


def zenoh_settings(args: argparse.Namespace, mode: str | None = None) -> Any:
    """The ``ZenohSettings`` of arguments parsed with :func:`add_zenoh_arguments`."""
    from mavguide.telemetry.network.config import ZenohSettings  # only the commands that use Zenoh load it

    return ZenohSettings(config_file=args.zenoh_config, mode=mode or args.zenoh_mode,
                         connect=list(args.zenoh_connect), listen=list(args.zenoh_listen))


def add_wind_model_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup,
                            what: str = "how the gusts enter the drag") -> None:
    """``--wind-model {push,airspeed}``: the two readings of the paper's Eq. 38 (docs/design.md)."""
    from mavguide.defaults import WIND_MODEL, WIND_MODEL_NAMES

    parser.add_argument("--wind-model", choices=WIND_MODEL_NAMES, default=WIND_MODEL,
                        help=f"{what}: push (a force from the gust alone) or airspeed (drag on the "
                             "air-relative velocity v - w) (default %(default)s)")


def read_json_file(path: Path | str, what: str) -> Any:
    """A JSON input file (:func:`mavguide.jsonfile.read_json`); raises :class:`UsageError` with the reason."""
    try:
        return read_json(path, what)
    except JsonFileError as exc:
        raise UsageError(str(exc)) from None


def install_stop_handlers(stop: threading.Event) -> None:
    """Make SIGINT and SIGTERM set ``stop``; the process then closes its session and exits.

    The handlers run in the main thread, which must therefore wait with a
    timeout (``stop.wait(0.2)``) rather than in a blocking call.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())


def signing_key(path: str | Path | None) -> bytes | None:
    """The key of ``--signing-key`` (None without it); UsageError if it cannot be used."""
    from mavguide.mavlink.signing import SigningKeyError, load_key

    if path is None:
        return None
    try:
        return load_key(path)
    except SigningKeyError as exc:
        raise UsageError(f"--signing-key: {exc}") from None
