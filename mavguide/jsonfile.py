"""The one reader of JSON input files: profiles, wind files, dispersions, a folder's settings.

A file is read only if it is a regular file (the open of a FIFO blocks until a
writer comes, a device such as ``/dev/zero`` never ends), at most
:data:`MAX_JSON_BYTES` of it, nested at most :data:`MAX_JSON_DEPTH` levels (the
parser recurses that deep), with no integer of more than :data:`MAX_INT_DIGITS`
digits (every field is a float or a 64-bit integer; a longer integer fits
neither, and Python refuses to convert more than 4300 digits). Anything else is
a :class:`JsonFileError` with a one-line reason that names the file.
"""
from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "MAX_INT_DIGITS", "JsonFileError", "read_json", "read_json_object"]

MIB = 2**20
MAX_JSON_BYTES = 16 * MIB
MAX_JSON_DEPTH = 32
#: 10**308 still converts to a float (the largest is 1.8e308); 309 digits may not.
MAX_INT_DIGITS = 308


class JsonFileError(ValueError):
    """A JSON input file that cannot be used (a one-line message naming the file)."""


def read_json(path: Path | str, what: str) -> Any:
    """The JSON value of the file ``path``; ``what`` names it in errors (``--profile``, ``settings.json``)."""
    path = Path(path)
    data = _read_regular(path, what)
    if _nesting(data) > MAX_JSON_DEPTH:
        raise JsonFileError(f"{what}: {path} nests deeper than {MAX_JSON_DEPTH} levels")
    try:
        return json.loads(data, parse_int=lambda text: _integer(text, what, path))
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
        if isinstance(exc, JsonFileError):
            raise
        raise JsonFileError(f"{what}: {path} is not JSON ({exc})") from None


def read_json_object(path: Path | str, what: str) -> dict[str, Any]:
    """:func:`read_json` of a file that must hold a JSON object."""
    value = read_json(path, what)
    if not isinstance(value, dict):
        raise JsonFileError(f"{what}: {path}: not a JSON object (a JSON {_kind(value)})")
    return value


def _read_regular(path: Path, what: str) -> bytes:
    """At most MAX_JSON_BYTES + 1 bytes of ``path``, refused at once unless it is a regular file."""
    try:
        # O_NONBLOCK: the open of a FIFO returns at once (then refused) instead of waiting for a writer.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise JsonFileError(f"{what}: cannot read {path}: {exc.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise JsonFileError(f"{what}: {path} is not a regular file ({_file_kind(mode)})")
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb") as fh:
            fd = -1  # the file object owns it now
            data = fh.read(MAX_JSON_BYTES + 1)
    except OSError as exc:
        raise JsonFileError(f"{what}: cannot read {path}: {exc.strerror}") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > MAX_JSON_BYTES:
        raise JsonFileError(f"{what}: {path} is larger than {MAX_JSON_BYTES // MIB} MiB")
    return data


def _integer(text: str, what: str, path: Path) -> int:
    digits = len(text) - text.startswith("-")
    if digits > MAX_INT_DIGITS:
        raise JsonFileError(f"{what}: {path} holds an integer of {digits} digits (at most {MAX_INT_DIGITS}: "
                            "no field holds more than a float)")
    return int(text)


def _file_kind(mode: int) -> str:
    kinds = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
             (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))
    return next((name for test, name in kinds if test(mode)), "not a plain file")


def _kind(value: Any) -> str:
    names = {list: "array", str: "string", bool: "boolean", int: "number", float: "number", type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _nesting(data: bytes) -> int:
    """Deepest bracket nesting outside strings (the parser would recurse that deep)."""
    depth = deepest = 0
    in_string = escaped = False
    for byte in data:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # quote
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):  # [ {
            depth += 1
            deepest = max(deepest, depth)
        elif byte in (0x5D, 0x7D):
            depth -= 1
    return deepest
