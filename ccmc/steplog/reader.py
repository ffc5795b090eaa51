"""Reading a step log: one bounded line at a time, each checked before the next is read.

:func:`read_log` gives the checked header and an iterator over the step lines. In a format-2
log every line must carry the chain hash of its content and of the line before it, and the
log must end with its closing record; the iterator raises :class:`LogIntegrityError` at the
first line where that fails, saying what was done to the log as far as it can be told:

- a line whose content does not match its own chain hash: changed after it was written;
- a line that does not follow the line before it: the step numbers tell a duplicated line
  (the same step twice), moved lines (a step after a later one), deleted lines (steps
  missing), or a line from elsewhere (the right step, the wrong predecessor);
- no closing record: the file was truncated at a line boundary or the run that wrote it
  crashed (which of the two cannot be told); a last line without its newline: the file was
  cut inside it, or the run crashed while writing it;
- a closing record that counts other steps than the log holds, or lines after it.

Anything else that is wrong with a line (not UTF-8, not JSON, a field of the wrong type, length
or value) is a :class:`~ccmc.errors.SpecError` located at ``file:line`` with the field.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from ccmc.errors import CcmcError, SpecError, SpecIssue
from ccmc.limits import MAX_LOG_LINE_BYTES
from ccmc.steplog.chain import KEYED, PLAIN, Chain, unseal
from ccmc.steplog.files import UnusableFileError, open_regular
from ccmc.steplog.jsonline import JsonLineError, parse_line
from ccmc.steplog.records import LoggedStep, LogHeader, Where, is_end, read_end, read_header, read_step

TAIL_TEXT = ',"chain":"..."}'
UNPROVEN_HINT = "replay the steps it has with --allow-unproven (allow_unproven=True)"


class LogIntegrityError(CcmcError):
    """A log is not whole as written: a line changed, missing, added or moved, or no closing record."""

    def __init__(self, file: str, line: int, message: str) -> None:
        self.file = file
        self.line = line
        self.message = message
        super().__init__(f"{file}:{line}: {message}")


class _Lines:
    """A log file's lines, one at a time, none longer than MAX_LOG_LINE_BYTES."""

    def __init__(self, file: str) -> None:
        self.file = file if file.isprintable() else ascii(file)  # shown in every message
        self.number = 0
        try:
            self._handle: IO[bytes] | None = open_regular(Path(file))
        except UnusableFileError as exc:
            raise SpecError([SpecIssue(self.file, 0, 0, "", f"cannot read the step log: {exc}")]) from None

    def next(self) -> tuple[bytes, bool] | None:
        """The next line without its newline and whether it had one; None at the end of the file."""
        if self._handle is None:
            return None
        try:
            raw = self._handle.readline(MAX_LOG_LINE_BYTES + 1)
        except OSError as exc:  # /proc/self/mem is a "regular file" that cannot be read
            reason = exc.strerror or type(exc).__name__
            raise SpecError(
                [SpecIssue(self.file, self.number + 1, 1, "", f"cannot read the step log: {reason}")]
            ) from None
        if not raw:
            return None
        self.number += 1
        if raw.endswith(b"\n"):
            return raw[:-1], True
        if len(raw) > MAX_LOG_LINE_BYTES:
            raise SpecError(
                [
                    SpecIssue(
                        self.file,
                        self.number,
                        1,
                        "",
                        f"the line is longer than {MAX_LOG_LINE_BYTES} bytes (MAX_LOG_LINE_BYTES); "
                        "a step log's lines are far shorter",
                    )
                ]
            )
        return raw, False

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def _json(where: Where, raw: bytes) -> Any:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError([SpecIssue(where.file, where.line, exc.start + 1, "", "not UTF-8 text")]) from None
    try:
        return parse_line(text)
    except JsonLineError as exc:
        raise SpecError([SpecIssue(where.file, where.line, exc.column, "", exc.message)]) from None


def _changed_header(file: str, content: bytes, key: bytes | None) -> LogIntegrityError:
    """The error for a sealed header that does not match its chain hash (with this key, or none)."""
    try:
        data = parse_line(content.decode("utf-8"))
    except (JsonLineError, UnicodeDecodeError):
        data = None
    declared = data.get("hash") if isinstance(data, dict) else None
    if key is None and declared == KEYED:
        return LogIntegrityError(file, 1, "the log's chain is keyed (hmac-sha256): give its key (--key-file)")
    if key is not None and declared == PLAIN:
        return LogIntegrityError(
            file,
            1,
            "a key was given but the log's chain is not keyed (sha256): anyone can rewrite such a log, "
            "so it cannot be verified with the key",
        )
    if key is not None:
        return LogIntegrityError(
            file, 1, "the header does not match its chain hash: the key is not the log's, or the header was changed"
        )
    return LogIntegrityError(file, 1, "the header was changed after it was written: it does not match its chain hash")


def _read_header(lines: _Lines, key: bytes | None, allow_unproven: bool) -> tuple[LogHeader, Chain | None]:
    """The checked header; its chain hash is checked before its content is parsed."""
    try:
        chain = Chain(key)
    except ValueError as exc:
        raise CcmcError(str(exc)) from None
    got = lines.next()
    where = Where(lines.file, 1)
    if got is None:
        raise where.error("", "the file is empty: not a ccmc step log")
    raw, ended = got
    sealed = unseal(raw)
    if sealed is not None and ended and not chain.matches(*sealed):
        raise _changed_header(lines.file, sealed[0], key)
    try:
        data = _json(where, sealed[0] if sealed else raw)
    except SpecError as exc:
        reason = exc.issues[0].message
        raise SpecError([replace(exc.issues[0], message=f"not a ccmc step log: {reason}")]) from None
    if sealed is None and isinstance(data, dict) and data.get("format_version") == 2 and "chain" in data:
        raise LogIntegrityError(
            lines.file, 1, f"the header's chain hash is not at its end ({TAIL_TEXT}): it was changed"
        )
    header = read_header(where, data)
    if header.format_version == 1:
        if key is not None:
            raise LogIntegrityError(lines.file, 1, "a key was given, but a format-1 log has no chain to verify")
        if not allow_unproven:
            raise LogIntegrityError(
                lines.file,
                1,
                "step log format 1 has no hash chain, so its completeness and order cannot be proven; "
                f"{UNPROVEN_HINT}, or log the run again",
            )
        return header, None
    if not ended:
        raise LogIntegrityError(lines.file, 1, "the file ends inside its header line: it was truncated")
    if sealed is None:
        raise LogIntegrityError(lines.file, 1, f"the header has no chain hash at its end ({TAIL_TEXT}): it was changed")
    if header.hash != chain.name:  # it matches the other hash: not as ccmc writes a log
        raise LogIntegrityError(
            lines.file, 1, f"the header says its lines are chained with {header.hash}, but they are with {chain.name}"
        )
    return replace(header, chain=sealed[1]), chain


def _next_step(lines: _Lines, chain: Chain) -> tuple[int, str] | None:
    """The step number and ``prev`` of the next line, if it is an intact step line (a look ahead)."""
    try:
        got = lines.next()
        sealed = unseal(got[0]) if got is not None and got[1] else None
        if sealed is None or not chain.matches(*sealed):
            return None
        data = parse_line(sealed[0].decode("utf-8"))
    except (SpecError, JsonLineError, UnicodeDecodeError):
        return None
    step, prev = (data.get("step"), data.get("prev")) if isinstance(data, dict) else (None, None)
    if isinstance(step, bool) or not isinstance(step, int) or not isinstance(prev, str):
        return None
    return step, prev


def _broken_link(
    data: dict[str, Any], line: int, previous: LoggedStep | None, after: tuple[int, str] | None, chain: str
) -> str:
    """What was done before ``line``, whose ``prev`` is not the chain of the line before it.

    ``after``: the step number and prev of the line after it, ``chain``: that of the line before it.
    """
    step = data.get("step")
    if not isinstance(step, int) or isinstance(step, bool):
        return f"line {line} was not written after line {line - 1}: a line was deleted, inserted or moved here"
    if previous is None:
        return (
            f"line {line} (step {step}) was not written right after the header: a step line was deleted "
            "before it, or lines of another log were put here"
        )
    p = previous.step
    if step > p + 1 and after == (p + 1, chain):
        return f"lines {line} and {line + 1} (steps {step} and {p + 1}) were swapped: lines were moved"
    if step == p:
        return f"step {step} appears twice (lines {line - 1} and {line}): a line was duplicated"
    if step < p:
        return f"step {step} comes after step {p} (line {line}): lines were moved or copied"
    if step > p + 1:
        missing = f"step {p + 1} is" if step == p + 2 else f"steps {p + 1} to {step - 1} are"
        return f"{missing} missing before line {line}: a line was deleted (or moved)"
    return (
        f"line {line} (step {step}) was not written after line {line - 1}: one of them was replaced, "
        "or lines of another log were put here"
    )


class LoggedSteps(Iterator[LoggedStep]):
    """The step lines of a log, each checked as it is read (see the module's docstring).

    After the last step, ``complete`` tells whether the log proved it is whole (its closing
    record was found and checked); ``notes`` say why not when ``allow_unproven`` let it pass.
    """

    def __init__(self, lines: _Lines, header: LogHeader, chain: Chain | None, allow_unproven: bool) -> None:
        self.header = header
        self.allow_unproven = allow_unproven
        self.complete: bool | None = None
        """True: the closing record was found and matches; False: not proven; None: not read to the end."""
        self.steps = 0
        self.final = header.chain
        """The chain hash of the last line read (the closing record's, once it is read)."""
        self.notes: list[str] = []
        self._lines = lines
        self._chain = chain
        self._gen = self._read_v2() if chain is not None else self._read_v1()
        if chain is None:
            self.notes.append("format 1: the log has no hash chain, so its completeness and order cannot be proven")

    def __next__(self) -> LoggedStep:
        return next(self._gen)

    def __iter__(self) -> LoggedSteps:
        return self

    def close(self) -> None:
        self._gen.close()
        self._lines.close()

    def __enter__(self) -> LoggedSteps:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def _unproven(self, line: int, message: str) -> None:
        if not self.allow_unproven:
            raise LogIntegrityError(self._lines.file, line, f"{message}; {UNPROVEN_HINT}")
        self.notes.append(f"{message} (its completeness cannot be proven)")
        self.complete = False

    def _read_v2(self) -> Generator[LoggedStep, None, None]:
        lines, file, chain = self._lines, self._lines.file, self._chain
        assert chain is not None
        previous: LoggedStep | None = None
        try:
            while True:
                got = lines.next()
                if got is None:
                    after = f"step {previous.step} (line {lines.number})" if previous else "the header (line 1)"
                    self._unproven(
                        lines.number + 1,
                        f"incomplete log: no closing record after {after}: the file was truncated, or the run "
                        "that wrote it crashed or was killed (which of the two cannot be told)",
                    )
                    return
                raw, ended = got
                number = lines.number
                if not ended:
                    self._unproven(
                        number,
                        f"line {number} is cut short (the file ends inside it): the file was truncated, "
                        "or the run crashed while writing this line",
                    )
                    return
                sealed = unseal(raw)
                if sealed is None:
                    raise LogIntegrityError(
                        file,
                        number,
                        f"this line has no chain hash at its end ({TAIL_TEXT}): it was changed or inserted",
                    )
                content, own = sealed
                if not chain.matches(content, own):
                    raise LogIntegrityError(
                        file,
                        number,
                        f"line {number} was changed after it was written: its content does not match its chain",
                    )
                where = Where(file, number)
                data = _json(where, content)
                linked = isinstance(data, dict) and data.get("prev") == self.final
                if is_end(data):
                    self._close(where, data, linked, own)
                    return
                if not linked:
                    following = _next_step(lines, chain)
                    raise LogIntegrityError(file, number, _broken_link(data, number, previous, following, self.final))
                step = read_step(where, data, self.header, chain=own)
                if previous is not None and step.step != previous.step + 1:
                    jump = f"step {previous.step} is followed by {step.step}"
                    raise where.error("step", f"step numbers go up by one: {jump}")
                previous = step
                self.final = own
                self.steps += 1
                yield step
        finally:
            lines.close()

    def _close(self, where: Where, data: dict[str, Any], linked: bool, own: str) -> None:
        counted = data.get("steps")
        counts = f"the closing record counts {counted} steps but the log has {self.steps}"
        if not linked:
            if isinstance(counted, int) and counted != self.steps:
                raise LogIntegrityError(where.file, where.line, f"{counts}: step lines were deleted or added")
            raise LogIntegrityError(
                where.file,
                where.line,
                f"the closing record was not written after line {where.line - 1}: "
                "lines before it were moved or replaced",
            )
        end = read_end(where, data)
        if end.steps != self.steps:
            raise LogIntegrityError(where.file, where.line, f"{counts}: the chain was rewritten")
        if self._lines.next() is not None:
            raise LogIntegrityError(
                where.file, where.line + 1, f"a line after the closing record (line {where.line}): a log ends with it"
            )
        self.final = own
        self.complete = True

    def _read_v1(self) -> Generator[LoggedStep, None, None]:
        lines, file = self._lines, self._lines.file
        try:
            while (got := lines.next()) is not None:
                raw, ended = got
                if not ended:
                    self.notes.append(f"line {lines.number} is cut short (the file ends inside it); not replayed")
                    break
                if not raw.strip():
                    continue
                where = Where(file, lines.number)
                yield read_step(where, _json(where, raw), self.header)
                self.steps += 1
            self.complete = False
        finally:
            lines.close()


def read_log(
    path: str | Path, *, key: bytes | None = None, allow_unproven: bool = False
) -> tuple[LogHeader, LoggedSteps]:
    """The checked header of a step log and an iterator over its checked steps.

    ``key``: the log's HMAC key, if it was written with one. ``allow_unproven``: read a log
    whose completeness cannot be proven (no closing record, a last line cut short, format 1)
    instead of raising :class:`LogIntegrityError`; its ``notes`` say so. Raises
    :class:`~ccmc.errors.SpecError` (located) for a malformed log.
    """
    lines = _Lines(str(path))
    try:
        header, chain = _read_header(lines, key, allow_unproven)
    except BaseException:
        lines.close()
        raise
    return header, LoggedSteps(lines, header, chain, allow_unproven)
