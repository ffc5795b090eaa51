"""Reading the files a log is, or names, without trusting them: regular files only, bounded.

A path may name a FIFO (opening it blocks, reading it waits for a writer), a device
(``/dev/zero`` never ends), a directory or a huge file. :func:`open_regular` looks before it
opens (``stat``, so no device is even opened), opens without blocking and checks again on the
open file (the path may have changed in between); :func:`read_regular` reads at most ``limit``
bytes. Neither puts a byte of the file in an error message.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path
from typing import IO

from ccmc.errors import CcmcError
from ccmc.limits import MAX_SPEC_BYTES


class UnusableFileError(CcmcError):
    """A file cannot be used; the message names the reason, never the content."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _reason(exc: OSError | ValueError) -> str:
    if isinstance(exc, FileNotFoundError):
        return "not found"
    if isinstance(exc, OSError):
        return exc.strerror or type(exc).__name__
    return str(exc)  # a NUL byte in the path


def check_regular(path: Path) -> os.stat_result:
    """``stat`` of ``path`` if it is a regular file; :class:`UnusableFileError` otherwise."""
    try:
        info = os.stat(path)
    except (OSError, ValueError) as exc:
        raise UnusableFileError(_reason(exc)) from None
    if not stat.S_ISREG(info.st_mode):
        raise UnusableFileError(f"{_kind(info.st_mode)}, not a regular file")
    return info


def open_regular(path: Path) -> IO[bytes]:
    """``path`` opened for binary reading, if it is a regular file (never blocks)."""
    check_regular(path)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except (OSError, ValueError) as exc:
        raise UnusableFileError(_reason(exc)) from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):  # replaced since the stat above
            raise UnusableFileError(f"{_kind(mode)}, not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb", buffering=65536)
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: Path, limit: int) -> bytes:
    """The bytes of the regular file ``path``; :class:`UnusableFileError` if it has more than ``limit``."""
    with open_regular(path) as handle:
        try:
            data = handle.read(limit + 1)
        except OSError as exc:  # /proc/self/mem is a "regular file" that cannot be read
            raise UnusableFileError(_reason(exc)) from None
    if len(data) > limit:
        raise UnusableFileError(f"larger than {limit} bytes")
    return data


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_hash(path: str | Path, limit: int = MAX_SPEC_BYTES) -> str:
    """SHA-256 of a regular file of at most ``limit`` bytes (:class:`UnusableFileError` otherwise)."""
    return sha256(read_regular(Path(path), limit))
