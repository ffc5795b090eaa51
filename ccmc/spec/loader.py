"""YAML loading that remembers where every value came from.

A file is read by :func:`ccmc.spec.files.read_bounded` (regular files only, at most
``MAX_SPEC_BYTES``), checked to be UTF-8 (a bad byte is reported at its line and column),
and turned into plain Python data by :mod:`ccmc.spec.compose` from the YAML parser's events,
so that no tag can construct an object and every value keeps its line and column.
pydantic errors are then mapped back to ``file:line:col: field: message``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from ccmc.errors import SpecError, SpecIssue, did_you_mean
from ccmc.limits import MAX_SPEC_BYTES, MAX_SPEC_DEPTH, MAX_SPEC_VALUES
from ccmc.spec.compose import C_LOADER, PY_LOADER, Budget, ComposeError, Composer
from ccmc.spec.files import UnreadableFileError, read_bounded
from ccmc.spec.text import MAX_SHOWN, cut, shown

PathKey = tuple[str | int, ...]
M = TypeVar("M", bound=BaseModel)

MAX_DEPTH = MAX_SPEC_DEPTH
"""(The name this limit had here first; ``ccmc.limits.MAX_SPEC_DEPTH``.)"""
MAX_NODES = MAX_SPEC_VALUES
"""(The name this limit had here first; ``ccmc.limits.MAX_SPEC_VALUES``.)"""
MAX_ISSUES = 50
"""Most issues one SpecError lists; the rest are counted in a last issue."""

__all__ = [
    "Budget",
    "Source",
    "capped",
    "check_kind",
    "cut",
    "format_path",
    "load_source",
    "parse_source",
    "shown",
    "validate",
]


@dataclass
class Source:
    """Plain data read from one file, with the position of every value in it."""

    file: str
    data: Any
    positions: dict[PathKey, tuple[int, int]] = field(default_factory=dict)
    parent: Source | None = None
    """For a file that ``extend``s another: the source of the values it did not set."""

    def locate(self, path: Sequence[str | int]) -> tuple[str, int, int]:
        """(file, line, column) of the value at ``path``, or of its nearest ancestor.

        A value not in this file is looked up in the files it extends, nearest first.
        """
        key = tuple(path)
        while True:
            src: Source | None = self
            while src is not None:
                if key in src.positions:
                    return (src.file, *src.positions[key])
                src = src.parent
            if not key:
                return (self.file, 0, 0)
            key = key[:-1]

    def issue(self, path: Sequence[str | int], message: str) -> SpecIssue:
        """A :class:`SpecIssue` for the value at ``path``, with its file, line and column."""
        file, line, column = self.locate(path)
        return SpecIssue(file, line, column, format_path(path), message)

    def without(self, prefixes: Sequence[PathKey]) -> Source:
        """A copy that (with its parents) no longer knows positions under ``prefixes``."""
        cut = {tuple(p) for p in prefixes}
        sizes = sorted({len(p) for p in cut})
        kept = {k: v for k, v in self.positions.items() if not any(k[:n] in cut for n in sizes)}
        parent = self.parent.without(list(cut)) if self.parent is not None else None
        return Source(self.file, self.data, kept, parent)


def format_path(path: Sequence[str | int]) -> str:
    """``('joints', 'd3', 'lower')`` -> ``joints.d3.lower``; list indices as ``[i]``; long keys and paths cut."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{cut(part)}" if out else cut(part)
        if len(out) > 2 * MAX_SHOWN:
            return out[: 2 * MAX_SHOWN - 3] + "..."
    return out


def _error(file: str, line: int, column: int, message: str, path: PathKey = ()) -> SpecError:
    return SpecError([SpecIssue(file, line, column, format_path(path), message)])


def load_source(path: str | Path, budget: Budget | None = None) -> Source:
    """Read a YAML file into a :class:`Source`; raise :class:`SpecError` on any problem.

    ``budget``: bytes and values left to read (shared by a robot file and the files it
    extends); default ``MAX_SPEC_BYTES`` and ``MAX_SPEC_VALUES`` for this file alone.
    """
    file = str(path)
    budget = budget if budget is not None else Budget(MAX_SPEC_BYTES)
    try:
        raw = read_bounded(path, budget.bytes)
    except UnreadableFileError as problem:
        if not problem.too_large:
            raise _error(file, 0, 0, problem.message) from None
        if budget.bytes >= MAX_SPEC_BYTES:
            message = f"the file is larger than {MAX_SPEC_BYTES} bytes (ccmc.limits.MAX_SPEC_BYTES)"
        else:
            message = (
                f"the file is larger than the {budget.bytes} bytes left of ccmc.limits.MAX_SPEC_BYTES "
                f"({MAX_SPEC_BYTES} bytes for a robot file and the files it extends together)"
            )
        raise _error(file, 1, 1, message) from None
    budget.bytes -= len(raw)
    return parse_source(raw, file, budget)


def parse_source(text: str | bytes, file: str = "<string>", budget: Budget | None = None) -> Source:
    """Parse YAML text (``str``, or UTF-8 ``bytes``) into a :class:`Source`."""
    budget = budget if budget is not None else Budget(MAX_SPEC_BYTES)
    if isinstance(text, str):
        try:
            raw = text.encode("utf-8")
        except UnicodeEncodeError as exc:  # a lone surrogate, from Python (a file is checked below)
            line, column = _line_column(text, exc.start)
            raise _error(file, line, column, "a lone surrogate character is not allowed; remove it") from None
    else:
        raw = text
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line, column = _line_column_bytes(raw, exc.start)
            message = f"byte 0x{raw[exc.start]:02x} is not UTF-8 text; save the file as UTF-8"
            raise _error(file, line, column, message) from None
    composed = _compose(raw, text, file, budget)
    if composed is None:
        raise _error(file, 1, 1, "the file is empty")
    data, positions = composed
    if not isinstance(data, dict):
        line, column = positions.get((), (1, 1))
        raise _error(file, line, column, "the top level must be a mapping of keys to values")
    return Source(file, data, positions)


def _compose(raw: bytes, text: str, file: str, budget: Budget) -> Any:
    """Composer(...).compose() on the text, every problem a located SpecError."""
    stream: str | bytes = raw if C_LOADER is not None else text
    loader = None
    composer = None
    try:
        loader = (C_LOADER or PY_LOADER)(stream)  # (PyYAML's own reader checks the characters here)
        composer = Composer(loader, budget)
        return composer.compose()
    except ComposeError as exc:
        # the field names keys of the file: shown only once the file looks like a ccmc file
        ours = composer is not None and _looks_ours(composer.top_keys())
        raise _error(file, exc.line + 1, exc.column + 1, exc.message, exc.path if ours else ()) from None
    except yaml.reader.ReaderError as exc:  # a control character, located by its offset in what was parsed
        if isinstance(stream, bytes):
            line, column = _line_column_bytes(raw, exc.position)
        else:
            line, column = _line_column(text, exc.position)
        problem = f"character #x{exc.character:04x} is not allowed in YAML; remove it"
        raise _error(file, line, column, problem) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        if exc.problem == _LIBYAML_TOO_DEEP and mark is not None:
            raise _too_deep(text, file, budget, mark.line, mark.column) from None
        problem = _cut(exc.problem or exc.context or "invalid YAML")
        if exc.problem and exc.context and exc.context_mark and exc.context_mark is not mark:
            cm = exc.context_mark
            problem += f" ({_cut(exc.context)} at line {cm.line + 1}, column {cm.column + 1})"
        raise _error(file, line, col, f"YAML syntax error: {problem}") from None
    except yaml.YAMLError as exc:  # not raised by PyYAML's parsers; kept so that nothing else escapes
        raise _error(file, 1, 1, f"YAML error: {type(exc).__name__}") from None
    finally:
        if loader is not None:
            loader.dispose()
        if composer is not None:
            budget.values -= composer.values


def _ccmc_keys() -> list[str]:
    from ccmc.spec.robot import RobotSpec
    from ccmc.spec.task import TaskSpec

    return sorted({f.alias or n for model in (RobotSpec, TaskSpec) for n, f in model.model_fields.items()})


def _looks_ours(keys: list[str]) -> bool:
    """True when some top-level key is a key of a robot or task file (or a misspelling of one)."""
    valid = _ccmc_keys()
    return any(k in valid for k in keys) or any(len(k) <= MAX_SHOWN and did_you_mean(k, valid) for k in keys)


_LIBYAML_TOO_DEEP = "exceeded maximum nesting depth"
"""libyaml's scanner stops at 1000 levels, before it gives the events of the first 64."""


def _too_deep(text: str, file: str, budget: Budget, line: int, column: int) -> SpecError:
    """libyaml refused nesting over 1000 levels at (line, column), 0-based: find the level past 64.

    The text up to that place nests less than 1000 deep, so composing it stops at the first
    level past ``MAX_SPEC_DEPTH`` (or, if it does not, the error stays at libyaml's place).
    """
    start = 0
    for _ in range(line):
        start = text.find("\n", start) + 1
        if start == 0:
            break
    prefix = text[: start + column]
    try:
        _compose(prefix.encode("utf-8"), prefix, file, Budget(budget.bytes, budget.values))
    except SpecError as exc:
        if "deeper than" in exc.issues[0].message:
            return exc
    return _error(
        file, line + 1, column + 1, f"nesting is deeper than {MAX_SPEC_DEPTH} levels (ccmc.limits.MAX_SPEC_DEPTH)"
    )


def _cut(text: str, limit: int = 200) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _line_column(text: str, index: int) -> tuple[int, int]:
    """1-based line and column of the character ``text[index]``."""
    line = text.count("\n", 0, index) + 1
    return line, index - text.rfind("\n", 0, index)


def _line_column_bytes(raw: bytes, offset: int) -> tuple[int, int]:
    """1-based line and column (in characters) of the byte ``raw[offset]`` of UTF-8 text."""
    offset = max(0, min(offset, len(raw)))
    start = raw.rfind(b"\n", 0, offset) + 1
    return raw.count(b"\n", 0, offset) + 1, len(raw[start:offset].decode("utf-8", "replace")) + 1


def _error_path(error: Any, data: Any) -> PathKey:
    """Drop the parts of a pydantic ``loc`` that are not in the data (union tags)."""
    path: list[str | int] = []
    current = data
    for part in error["loc"]:
        in_dict = isinstance(current, dict) and part in current
        in_list = isinstance(current, list) and isinstance(part, int) and 0 <= part < len(current)
        if in_dict or in_list:
            path.append(part)
            current = current[part]
    ctx = error.get("ctx") or {}
    if error["type"] == "unknown_key" and "key" in ctx:
        path.append(ctx["key"])
    if error["type"] == "missing" and isinstance(current, dict) and error["loc"]:
        path.append(error["loc"][-1])  # name the missing key (located at its mapping)
    if error["type"] in ("union_tag_invalid", "union_tag_not_found") and "discriminator" in ctx:
        key = str(ctx["discriminator"]).strip("'")
        if isinstance(current, dict) and key in current:
            path.append(key)
    return tuple(path)


def _got(value: Any) -> str:
    """The ``(got ...)`` tail of a type error, with a hint for the YAML surprises."""
    if isinstance(value, bool):
        return f"(got {value}: YAML reads true/false, yes/no and on/off as booleans; write a number or quote text)"
    if isinstance(value, str) and _is_number_text(value):
        return f"(got {shown(value)}: a number in quotes is text; write it without quotes)"
    return f"(got {shown(value)})"


def _is_number_text(text: str) -> bool:
    if len(text) > 40:
        return False
    try:
        float(text)
    except ValueError:
        return False
    return True


def _message(error: Any) -> str:
    kind = error["type"]
    msg = str(error["msg"])
    if kind == "missing":
        return "required key is missing"
    ctx = error.get("ctx") or {}
    if kind == "union_tag_invalid":
        tags = [t.strip().strip("'") for t in str(ctx.get("expected_tags", "")).split(",")]
        tag = str(ctx.get("tag", ""))
        what = str(ctx.get("discriminator", "kind")).strip("'")
        return f"unknown {what} {shown(tag)}{did_you_mean(tag, tags)}; choose from {', '.join(tags)}"
    if kind == "union_tag_not_found":
        what = str(ctx.get("discriminator", "kind")).strip("'")
        return f"required key '{what}' is missing"
    if kind in {"literal_error", "enum"}:
        got = error.get("input")
        return f"{msg} {_got(got)}" if got is not None and "got" not in msg else msg
    if kind.endswith("_type") or kind.endswith("_parsing"):
        return f"{msg} {_got(error.get('input'))}"
    if msg.startswith("Value error, "):
        return msg[len("Value error, ") :]
    if msg.startswith("Assertion failed, "):
        return msg[len("Assertion failed, ") :]
    return msg


def check_kind(model: type[BaseModel], source: Source, error: SpecError | None = None) -> None:
    """Refuse (with ``error``, or a general one) a file none of whose top-level keys is a key of ``model``.

    A key close to one (a misspelling, with a did-you-mean) counts: the file is then meant as one
    of ours, and its messages may quote it. Another kind of file is refused without a word of it.
    """
    valid = [f.alias or name for name, f in model.model_fields.items()]
    if any(key in valid for key in source.data):
        return
    if any(len(key) <= MAX_SHOWN and did_you_mean(key, valid) for key in source.data):
        return
    kind = model.__name__.removesuffix("Spec").lower()
    line, column = source.positions.get((), (1, 1))
    message = f"not a {kind} file: none of its top-level keys is a {kind} key ({', '.join(valid)})"
    raise error or SpecError([SpecIssue(source.file, line, column, "", message)])


def validate(model: type[M], source: Source) -> M:
    """Validate ``source.data`` against a pydantic model; map errors to file positions.

    A file with none of the model's keys is refused first (:func:`check_kind`). At most
    ``MAX_ISSUES`` issues are listed (a last one counts the rest).
    """
    check_kind(model, source)
    try:
        return model.model_validate(source.data, context={"hints": MAX_ISSUES})
    except ValidationError as exc:
        messages: dict[PathKey, list[str]] = {}
        refused: set[PathKey] = set()  # paths where a union member took the type and refused the value
        stopped = False
        for err in exc.errors(include_url=False):
            path = _error_path(err, source.data)
            if path not in messages and len(messages) >= 4 * MAX_ISSUES:
                stopped = True  # enough to list MAX_ISSUES (a union gives a few per value)
                break
            message = _message(err)
            if err["type"] == "value_error" and path not in refused:
                refused.add(path)
                messages[path] = []  # that member explains it: drop the others' "should be a ..."
            elif path in refused and err["type"] != "value_error":
                continue
            if message not in messages.setdefault(path, []):
                messages[path].append(message)
        # a union reports every member; where a deeper error explains a value, drop the shallow one
        explained = {path[:k] for path in messages for k in range(len(path))}
        specific = [(path, found) for path, found in messages.items() if path not in explained]
        issues = [source.issue(path, _join_union(found)) for path, found in specific]
        raise SpecError(capped(issues, more=stopped)) from None


def capped(issues: list[SpecIssue], more: bool = False) -> list[SpecIssue]:
    """``issues``, or the first ``MAX_ISSUES`` of them and one that says there are more.

    ``more``: there are more problems than ``issues`` (the checks stopped early).
    """
    if len(issues) <= MAX_ISSUES and not more:
        return issues
    last = issues[min(MAX_ISSUES, len(issues) - 1)]
    counted = f"{len(issues) - MAX_ISSUES} more problems" if not more else "more problems"
    note = f"{counted} like the ones above are not listed; fix those first"
    return [*issues[:MAX_ISSUES], SpecIssue(last.file, last.line, last.column, last.field, note)]


def _join_union(messages: list[str]) -> str:
    """One message for the members of a union that all rejected a value's type.

    ``float | str`` gives "Input should be a valid number (got [1])" and "... a valid string
    (got [1])"; say it once: "Input should be a valid number or a valid string (got [1])".
    """
    head, tail = "Input should be ", None
    parts = []
    for m in messages:
        if not m.startswith(head) or " (got " not in m:
            return "; ".join(messages)
        what, got = m[len(head) :].split(" (got ", 1)
        if tail not in (None, got):
            return "; ".join(messages)
        tail = got
        parts.append(what)
    return f"{head}{' or '.join(parts)} (got {tail}" if tail is not None else "; ".join(messages)
