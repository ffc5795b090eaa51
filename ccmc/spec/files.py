"""Reading a spec file's bytes: regular files only, never more than a limit.

The file is checked with ``stat`` before it is opened (a device, FIFO or socket is refused
without opening it, so a FIFO cannot block and a device sees no ``open``), opened with
``O_NONBLOCK`` (a file swapped for a FIFO in between still cannot block), checked again on
the open descriptor, and read up to ``limit + 1`` bytes: a file that is larger, or grows
while it is read, is refused after at most that many bytes.

Inside :func:`recording`, every read (its bytes' SHA-256, or why it failed) and every path
resolved with :func:`resolve_path` is noted: the inputs a result depends on, which is how
``ccmc validate``'s cache (:mod:`ccmc.validate_cache`) knows when a result is out of date.
"""

from __future__ import annotations

import errno
import hashlib
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
_FLAGS |= getattr(os, "O_BINARY", 0)
_CHUNK = 1 << 16


Dependency = tuple[str, str, int, str]
"""One input noted by :func:`recording`: ("read", path, limit, sha256 or "!" + why it could
not be read), or ("resolve", path, 0, the resolved path or "!" + the error's type)."""

_noted: ContextVar[list[Dependency] | None] = ContextVar("ccmc_files_noted", default=None)


@contextmanager
def recording() -> Iterator[list[Dependency]]:
    """Note every file read and path resolved (in this thread or task) into the list yielded."""
    noted: list[Dependency] = []
    token = _noted.set(noted)
    try:
        yield noted
    finally:
        _noted.reset(token)


def resolve_path(path: Path) -> Path:
    """``path.resolve()`` (symlinks followed), noted inside :func:`recording`; its errors pass through."""
    noted = _noted.get()
    try:
        resolved = path.resolve()
    except (OSError, ValueError, RuntimeError) as exc:
        if noted is not None:
            noted.append(("resolve", str(path), 0, "!" + type(exc).__name__))
        raise
    if noted is not None:
        noted.append(("resolve", str(path), 0, str(resolved)))
    return resolved


class UnreadableFileError(Exception):
    """Why a file cannot be read; ``message`` says it for the user (no content of the file)."""

    def __init__(self, message: str, too_large: bool = False) -> None:
        super().__init__(message)
        self.message = message
        self.too_large = too_large


def _kind(mode: int) -> str | None:
    """Why a file of this mode is not read, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a directory, not a file"
    if stat.S_ISFIFO(mode):
        return "is a FIFO (named pipe), not a regular file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a regular file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a regular file"
    return "is not a regular file"


def _reason(exc: OSError | ValueError) -> str:
    if isinstance(exc, FileNotFoundError):
        return "file not found"
    if isinstance(exc, PermissionError):
        return "cannot read file: permission denied"
    if isinstance(exc, OSError) and exc.errno in (errno.ENAMETOOLONG, errno.ELOOP, errno.EILSEQ):
        return f"cannot use this file name: {exc.strerror}"
    if isinstance(exc, OSError):
        return f"cannot read file: {exc.strerror or type(exc).__name__}"
    return f"cannot use this file name: {exc}"  # a NUL byte, an unencodable character


def read_bounded(path: str | Path, limit: int) -> bytes:
    """The bytes of the regular file ``path``; :class:`UnreadableFileError` if not one or over ``limit`` bytes."""
    noted = _noted.get()
    if noted is None:
        return _read(path, limit)
    try:
        data = _read(path, limit)
    except UnreadableFileError as exc:
        noted.append(("read", str(path), limit, "!" + exc.message))
        raise
    noted.append(("read", str(path), limit, hashlib.sha256(data).hexdigest()))
    return data


def _read(path: str | Path, limit: int) -> bytes:
    try:
        problem = _kind(os.stat(path).st_mode)
        if problem is not None:
            raise UnreadableFileError(problem)
        fd = os.open(path, _FLAGS)
    except (OSError, ValueError) as exc:
        raise UnreadableFileError(_reason(exc)) from None
    try:
        info = os.fstat(fd)
        problem = _kind(info.st_mode)
        if problem is not None:
            raise UnreadableFileError(problem)
        if info.st_size > limit:
            raise UnreadableFileError(f"the file is larger than {limit} bytes", too_large=True)
        chunks: list[bytes] = []
        size = 0
        while size <= limit:
            chunk = os.read(fd, min(_CHUNK, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > limit:
            raise UnreadableFileError(f"the file is larger than {limit} bytes", too_large=True)
        return b"".join(chunks)
    except OSError as exc:
        raise UnreadableFileError(_reason(exc)) from None
    finally:
        os.close(fd)
