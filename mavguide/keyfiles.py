"""Private key files, read and written as ssh treats them (no dependencies: every layer may use it).

Reading (:func:`read_private`): the path must be a regular file (``/dev/zero``, a FIFO or
a folder is refused before anything is read: the file is opened non-blocking and
``fstat``-ed), accessible by its owner only (no group or other permission bits, ssh's
rule for private keys), and at most a given size (one byte more is read to tell).

Writing (:func:`write_file`): the data goes to a fresh file in the same folder, created
exclusively with its final mode, then renamed into place: an existing file keeps neither
its mode nor its contents, and a symbolic link at the path is replaced, never followed.
Without ``overwrite`` the new file is hard-linked into place, which fails if anything,
even a dangling link, is already there.
"""
from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

__all__ = ["KeyFileError", "PRIVATE_MODE", "read_private", "write_file"]

PRIVATE_MODE = 0o600


class KeyFileError(ValueError):
    """A key file that cannot be read or written (the message says why, naming the file)."""


def read_private(path: str | Path, limit: int) -> bytes:
    """At most ``limit`` bytes of a private regular file; KeyFileError if it is not one or is larger."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as exc:
        raise KeyFileError(f"cannot read {path}: {exc.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise KeyFileError(f"{path} is not a regular file")
        if mode & 0o077:
            raise KeyFileError(f"{path} is accessible by others (mode {stat.S_IMODE(mode):04o}): "
                               f"a private key must be readable by its owner only (chmod 600 {path})")
        data = _read_up_to(fd, limit + 1)
    except OSError as exc:
        raise KeyFileError(f"cannot read {path}: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise KeyFileError(f"{path} is larger than {limit} bytes")
    return data


def _read_up_to(fd: int, size: int) -> bytes:
    chunks: list[bytes] = []
    left = size
    while left > 0:
        chunk = os.read(fd, left)
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def write_file(path: str | Path, data: bytes, *, mode: int = PRIVATE_MODE, overwrite: bool = False) -> None:
    """Write ``data`` to ``path`` with ``mode``, through a fresh file renamed into place (see the module)."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise KeyFileError(f"cannot write {path}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)
    except FileExistsError:
        raise KeyFileError(f"{path} exists (use --force to replace it)") from None
    except OSError as exc:
        raise KeyFileError(f"cannot write {path}: {exc.strerror}") from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
