"""Writing the robot file: checked target, a temporary file next to it, verified, then renamed over it.

A failed write (a full disk, a read-only directory, a check that fails) leaves the target as
it was and no temporary file behind. Only a regular file (or a new name in an existing
directory) is written: a directory, a device such as ``/dev/full``, a FIFO or a socket is
refused before anything is opened. A symlink is followed: the file it points to is replaced.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path

from ccmc.output import OutputError
from ccmc.urdf.names import shown

_SHOWN_PATH = 200


def _error(out: str, message: str) -> OutputError:
    return OutputError(f"--out {shown(out, _SHOWN_PATH)}: {message}")


def target_of(out: str | Path) -> tuple[Path, os.stat_result | None]:
    """The file ``out`` names (symlinks followed) and its status if it exists; :class:`OutputError`
    for a directory, a special file, a missing directory or a path the system refuses."""
    text = str(out)
    if not text.strip():
        raise _error(text, "give the name of the robot file to write, e.g. --out robot.yaml")
    try:
        target = Path(os.path.realpath(out))
        try:
            info: os.stat_result | None = os.stat(target)
        except FileNotFoundError:
            info = None
        parent = os.stat(target.parent)
    except FileNotFoundError:
        raise _error(text, f"directory {shown(str(Path(text).parent), _SHOWN_PATH)} does not exist") from None
    except OSError as exc:
        raise _error(text, f"cannot use this path: {exc.strerror or exc}") from None
    except (ValueError, UnicodeError) as exc:  # a NUL byte, an unencodable character
        raise _error(text, f"cannot use this path: {exc}") from None
    if info is not None and stat.S_ISDIR(info.st_mode):
        raise _error(text, "is a directory; give a file name in it, e.g. --out DIR/robot.yaml")
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise _error(
            text,
            "is not a regular file (a device, FIFO or socket); give a file name, or leave out --out to print the robot",
        )
    if not stat.S_ISDIR(parent.st_mode):
        raise _error(text, f"{shown(str(target.parent), _SHOWN_PATH)} is not a directory")
    return target, info


def write_atomically(out: str | Path, data: bytes, check: Callable[[Path], None]) -> Path:
    """Write ``data`` to ``out``: a temporary file in its directory, ``check(temporary)``, rename.

    ``check`` reads the temporary file back and raises if it is not what was meant; then
    nothing is written. Returns the file written. Raises :class:`OutputError` for a system
    error, or what ``check`` raised; in both cases no file is left behind.
    """
    text = str(out)
    target, existing = target_of(out)
    temporary = target.parent / f".{target.name[:64]}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as exc:
        raise _error(
            text, f"cannot write a file in {shown(str(target.parent), _SHOWN_PATH)}: {exc.strerror or exc}"
        ) from None
    try:
        try:
            if existing is not None:
                os.fchmod(fd, stat.S_IMODE(existing.st_mode))
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        check(temporary)
        os.replace(temporary, target)
    except OSError as exc:
        _remove(temporary)
        raise _error(text, f"cannot write: {exc.strerror or exc}") from None
    except BaseException:
        _remove(temporary)
        raise
    return target


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)
