"""Output files written whole or not at all, checked before the work that fills them.

:class:`Outputs` is a set of files written together. :meth:`Outputs.add` checks a target at
once (not a directory, no parent that is a file, writable) and opens a temporary file beside
it, in the same folder and so on the same file system; the content goes there
(:meth:`Outputs.path`, :meth:`Outputs.write_text`), and :meth:`Outputs.commit` renames every
temporary file onto its target. A failure before the commit (disk full, Ctrl-C, any error)
removes the temporary files: each target is left as it was, absent or the previous good file,
never half written. A target that is a character device or a FIFO (``/dev/null``,
``/dev/stdout``, a pipe) is a stream: it is written in place and nothing is renamed onto it.

Every failure is an :class:`OutputError` that names the target and the reason. Text is
written as UTF-8; JSON is strict (:func:`strict_json`: no ``NaN`` or ``Infinity`` tokens).
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from ccmc.errors import CcmcError, InputError

TEMP_SUFFIX = ".tmp"
"""Temporary files are ``.<name>.<random>.tmp<suffix>`` beside the target (hidden, same suffix)."""


MAGIC_LINKS = ("/proc/", "/dev/fd/", "/dev/stdout", "/dev/stderr")
"""Paths that name an open file of a process: written in place, like a stream (a regular file
behind ``/dev/stdout`` is the shell's redirection, which a rename would bypass)."""


class OutputError(CcmcError):
    """An output file or stream cannot be written (the message names it and says why).

    ``reason`` is the why alone (``No space left on device``), so that a caller who knows the
    file by another name (a command's option) can say it again with that name."""

    def __init__(self, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.reason = reason or message


def reason(exc: OSError) -> str:
    """The human part of an OSError: ``No space left on device``."""
    return exc.strerror or str(exc) or type(exc).__name__


def _describe(what: str, path: str | Path) -> str:
    return f"{what} {path}" if what else str(path)


def _stream_kind(mode: int) -> str | None:
    """'a FIFO' / 'a character device' for the streams written in place; None for others."""
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    return None


def _refused_kind(mode: int) -> str | None:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISBLK(mode):
        return "a block device"
    return None


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _existing_ancestor(path: Path) -> Path:
    """The nearest ancestor of ``path`` that exists (as anything)."""
    p = path
    while not os.path.lexists(p) and p.parent != p:
        p = p.parent
    return p


def ensure_directory(folder: Path, what: str, target: str | Path) -> None:
    """Create ``folder`` (and its parents) unless it is a directory; OutputError naming a part that is not one."""
    if folder.is_dir():
        return
    blocker = _existing_ancestor(folder)
    if os.path.lexists(blocker) and not blocker.is_dir():
        raise OutputError(f"cannot write {_describe(what, target)}: {blocker} is not a directory")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder {folder} for {_describe(what, target)}: {reason(exc)}") from None


def prepare_directory(path: str | Path, what: str = "the output folder") -> Path:
    """``path`` as a directory ccmc can write into: created if missing, checked by writing a probe file.

    OutputError ``cannot write into <what> <path>: <why>`` otherwise.
    """
    folder = Path(path)
    where = _describe(what, path)
    try:
        if os.path.lexists(folder) and not folder.is_dir():
            raise OutputError(f"cannot write into {where}: it is not a directory")
        blocker = _existing_ancestor(folder)
        if not folder.is_dir() and os.path.lexists(blocker) and not blocker.is_dir():
            raise OutputError(f"cannot write into {where}: {blocker} is not a directory")
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".ccmc-probe.", suffix=TEMP_SUFFIX)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write into {where}: {reason(exc)}") from None
    except ValueError as exc:  # a NUL byte in the path
        raise InputError(f"{_describe(what, repr(str(path)))} is not a valid path: {exc}") from None
    return folder


@dataclass
class _Target:
    given: Path
    """The path as given (for messages)."""
    what: str
    final: Path
    """The real file the temporary one is renamed onto (the target itself for a stream)."""
    temp: Path | None
    """The temporary file beside ``final``; None for a stream (written in place)."""
    mode: int
    """Permissions of the file after the commit: the replaced file's, else 0o666 less the umask."""
    fd: int | None = None
    """A FIFO held open from the check to the commit, so its reader does not see an early end."""
    owner: tuple[int, int] | None = None

    @property
    def stream(self) -> bool:
        return self.temp is None


class Outputs:
    """Files written together: checked and opened by :meth:`add`, all renamed into place by :meth:`commit`.

    Use as a context manager: leaving the block without :meth:`commit` (an exception, an early
    return) removes every temporary file. ``protect`` lists input files no output may replace.
    """

    def __init__(self, protect: Iterable[str | Path] = ()) -> None:
        self._targets: dict[Path, _Target] = {}
        self._protected = {os.path.realpath(p): str(p) for p in protect}
        self.committed = False

    # -- checking and opening ------------------------------------------------------------------
    def add(self, path: str | Path, what: str = "the output file") -> bool:
        """Check ``path`` now and open its temporary file; True if it is a file, False for a stream.

        Adding the same path again is a no-op; a second name for one file is an InputError.
        """
        given = Path(path)
        if given in self._targets:
            known = self._targets[given]
            if known.what != what:
                raise InputError(f"{_describe(what, path)} is also {known.what}; give each output its own file")
            return not known.stream
        try:
            target = self._open(given, what)
        except InputError:
            raise
        except ValueError as exc:  # a NUL byte in the path
            raise InputError(f"{_describe(what, repr(str(path)))} is not a valid path: {exc}") from None
        except OSError as exc:
            raise OutputError(f"cannot write {_describe(what, path)}: {reason(exc)}") from None
        for other in self._targets.values():
            if os.path.realpath(other.final) == os.path.realpath(target.final) and not target.stream:
                self._drop(target)
                raise InputError(
                    f"{_describe(what, path)} and {_describe(other.what, other.given)} are the same file; "
                    "give each output its own file"
                )
        self._targets[given] = target
        return not target.stream

    def _open(self, given: Path, what: str) -> _Target:
        try:
            st: os.stat_result | None = os.stat(given)
        except FileNotFoundError:
            st = None
        except NotADirectoryError:
            blocker = _existing_ancestor(given.parent)
            raise OutputError(f"cannot write {_describe(what, given)}: {blocker} is not a directory") from None
        if st is not None:
            refused = _refused_kind(st.st_mode)
            if refused == "a directory":
                raise OutputError(f"cannot write {_describe(what, given)}: it is a directory; give a file path")
            if refused:
                raise OutputError(f"cannot write {_describe(what, given)}: it is {refused}; give a file path")
            if _stream_kind(st.st_mode) or str(given.absolute()).startswith(MAGIC_LINKS):
                return self._open_stream(given, what, st)
        final = Path(os.path.realpath(given))
        if st is not None:
            try:
                same = os.path.samestat(st, os.stat(final))
            except OSError:
                same = False
            if not same:  # a link that does not resolve to a path (/proc/self/fd/1 of a file)
                return self._open_stream(given, what, st)
        if str(final) in self._protected:
            raise InputError(
                f"{_describe(what, given)} would replace the input file {self._protected[str(final)]}; "
                "give another output path"
            )
        ensure_directory(final.parent, what, given)
        if st is not None and not os.access(final, os.W_OK):
            raise OutputError(f"cannot write {_describe(what, given)}: the file is read-only")
        mode = stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_umask()
        owner = (st.st_uid, st.st_gid) if st is not None and st.st_uid != os.geteuid() else None
        prefix = "." + final.name[:80] + "."
        fd, temp = tempfile.mkstemp(dir=final.parent, prefix=prefix, suffix=TEMP_SUFFIX + final.suffix[:16])
        os.close(fd)
        return _Target(given, what, final, Path(temp), mode, owner=owner)

    def _open_stream(self, given: Path, what: str, st: os.stat_result) -> _Target:
        if stat.S_ISFIFO(st.st_mode):
            try:
                fd = os.open(given, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as exc:
                if exc.errno == errno.ENXIO:
                    message = f"cannot write {_describe(what, given)}: no process is reading the FIFO"
                    raise OutputError(message) from None
                raise
            os.set_blocking(fd, True)
            return _Target(given, what, given, None, 0, fd=fd)
        os.close(os.open(given, os.O_WRONLY))  # permission, read-only file system: now, not after the run
        return _Target(given, what, given, None, 0)

    def __contains__(self, path: object) -> bool:
        return isinstance(path, str | Path) and Path(path) in self._targets

    # -- writing ---------------------------------------------------------------------------------
    def _target(self, path: str | Path) -> _Target:
        given = Path(path)
        if given not in self._targets:
            self.add(given)
        return self._targets[given]

    def path(self, path: str | Path) -> Path:
        """Where to write the content of ``path`` now: its temporary file, or the stream itself."""
        t = self._target(path)
        return t.final if t.temp is None else t.temp

    def is_stream(self, path: str | Path) -> bool:
        """True if ``path`` is written in place (a character device or a FIFO)."""
        return self._target(path).stream

    @contextmanager
    def writing(self, path: str | Path) -> Iterator[Path]:
        """Yield :meth:`path`; an OSError while writing becomes an OutputError naming ``path``."""
        t = self._target(path)
        try:
            yield self.path(path)
        except OSError as exc:
            raise OutputError(f"cannot write {_describe(t.what, t.given)}: {reason(exc)}", reason(exc)) from None
        except OutputError as exc:  # a writer that names its (temporary) file itself
            raise OutputError(f"cannot write {_describe(t.what, t.given)}: {exc.reason}", exc.reason) from None

    def write_text(self, path: str | Path, text: str) -> None:
        """Write ``text`` (UTF-8, no newline translation) as the content of ``path``."""
        with self.writing(path) as where, open(where, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    def write_bytes(self, path: str | Path, data: bytes) -> None:
        with self.writing(path) as where, open(where, "wb") as fh:
            fh.write(data)

    def guard(self, path: str | Path, function: Callable[..., Any]) -> Callable[..., Any]:
        """``function`` with any OSError it raises turned into an OutputError naming ``path``."""

        def guarded(*args: Any, **kwargs: Any) -> Any:
            with self.writing(path):
                return function(*args, **kwargs)

        return guarded

    # -- ending ----------------------------------------------------------------------------------
    def commit(self) -> list[Path]:
        """Flush every temporary file to disk and rename it onto its target; the targets, in order."""
        done: list[Path] = []
        for t in self._targets.values():
            try:
                if t.temp is not None:
                    fd = os.open(t.temp, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
                    os.chmod(t.temp, t.mode)
                    if t.owner is not None:  # else the new file keeps our owner; its content is what matters
                        with suppress(OSError):
                            os.chown(t.temp, *t.owner)
                    os.replace(t.temp, t.final)
                    t.temp = None
                elif t.fd is not None:
                    os.close(t.fd)
                    t.fd = None
            except OSError as exc:
                self.discard()
                raise OutputError(f"cannot write {_describe(t.what, t.given)}: {reason(exc)}") from None
            done.append(t.given)
        self.committed = True
        self._targets.clear()
        return done

    def _drop(self, t: _Target) -> None:
        if t.temp is not None:
            with suppress(OSError):
                os.unlink(t.temp)
            t.temp = None
        if t.fd is not None:
            with suppress(OSError):
                os.close(t.fd)
            t.fd = None

    def discard(self) -> None:
        """Remove every temporary file (targets stay as they were)."""
        for t in self._targets.values():
            self._drop(t)
        self._targets.clear()

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.discard()


def write_text_file(path: str | Path, text: str, what: str = "the output file") -> Path:
    """Write one text file whole or not at all (see :class:`Outputs`)."""
    with Outputs() as outs:
        outs.add(path, what)
        outs.write_text(path, text)
        outs.commit()
    return Path(path)


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    return value


def strict_json(data: Any, *, indent: int | None = 2, sort_keys: bool = False) -> str:
    """RFC 8259 JSON text (ASCII): a number that is not finite is written as ``null``.

    Python's ``json`` writes ``NaN`` and ``Infinity``, which JSON parsers refuse. Callers for
    which a non-finite value is an error (``ccmc fk``) check before; for figures that were not
    measured, null is the honest value.
    """
    return json.dumps(_finite_or_none(data), indent=indent, sort_keys=sort_keys, allow_nan=False)
