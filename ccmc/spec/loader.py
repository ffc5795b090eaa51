"""YAML loading that remembers where every value came from.

Files are composed with PyYAML's *safe* loader into a node tree and turned into
plain Python data (dict, list, str, int, float, bool, None) by hand, so that no tag
can construct an arbitrary object and every value keeps its line and column.
pydantic errors are then mapped back to ``file:line:col: field: message``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from ccmc.errors import SpecError, SpecIssue, did_you_mean

PathKey = tuple[str | int, ...]
M = TypeVar("M", bound=BaseModel)

MAX_DEPTH = 64
MAX_NODES = 200_000

_SAFE_SCALAR_TAGS = {
    "tag:yaml.org,2002:str",
    "tag:yaml.org,2002:int",
    "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool",
    "tag:yaml.org,2002:null",
}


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
        cut = [tuple(p) for p in prefixes]
        kept = {k: v for k, v in self.positions.items() if not any(k[: len(p)] == p for p in cut)}
        parent = self.parent.without(cut) if self.parent is not None else None
        return Source(self.file, self.data, kept, parent)


def format_path(path: Sequence[str | int]) -> str:
    """``('joints', 'd3', 'lower')`` -> ``joints.d3.lower``; list indices as ``[i]``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _tag_message(tag: str) -> str:
    shown = "!!" + tag.removeprefix("tag:yaml.org,2002:") if tag.startswith("tag:yaml.org,2002:") else tag
    return f"unsupported YAML tag '{shown}'; only plain mappings, lists, numbers, strings and booleans are allowed"


class _Builder:
    """Turns a composed YAML node tree into plain data, recording positions."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.positions: dict[PathKey, tuple[int, int]] = {}
        self.nodes = 0
        self._scalars = yaml.SafeLoader("")

    def fail(self, node: yaml.Node, path: PathKey, message: str, at_node: bool = False) -> SpecError:
        """An error at the entry of ``path`` (its key, like every issue), or at ``node`` itself."""
        mark = node.start_mark
        line, column = (mark.line + 1, mark.column + 1)
        if not at_node and path in self.positions:
            line, column = self.positions[path]
        return SpecError([SpecIssue(self.file, line, column, format_path(path), message)])

    def build(self, node: yaml.Node, path: PathKey) -> Any:
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise self.fail(node, path, f"the file has more than {MAX_NODES} values (aliases expand too far?)")
        if len(path) > MAX_DEPTH:
            raise self.fail(node, path, f"nesting is deeper than {MAX_DEPTH} levels")
        mark = node.start_mark
        self.positions.setdefault(path, (mark.line + 1, mark.column + 1))
        if isinstance(node, yaml.MappingNode):
            if node.tag != "tag:yaml.org,2002:map":
                raise self.fail(node, path, _tag_message(node.tag))
            out: dict[str, Any] = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                    raise self.fail(key_node, path, "mapping keys must be plain names", at_node=True)
                key = str(self._scalar(key_node, path))
                if key in out:
                    raise self.fail(key_node, (*path, key), f"duplicate key '{key}'", at_node=True)
                kmark = key_node.start_mark
                self.positions[(*path, key)] = (kmark.line + 1, kmark.column + 1)
                out[key] = self.build(value_node, (*path, key))
            return out
        if isinstance(node, yaml.SequenceNode):
            if node.tag != "tag:yaml.org,2002:seq":
                raise self.fail(node, path, _tag_message(node.tag))
            return [self.build(item, (*path, i)) for i, item in enumerate(node.value)]
        assert isinstance(node, yaml.ScalarNode)
        return self._scalar(node, path)

    def _scalar(self, node: yaml.ScalarNode, path: PathKey) -> Any:
        if node.tag not in _SAFE_SCALAR_TAGS:
            raise self.fail(node, path, _tag_message(node.tag))
        try:
            value = self._scalars.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError, LookupError) as exc:  # '!!float' of '' -> IndexError
            raise self.fail(node, path, f"cannot read value {node.value!r}: {exc}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise self.fail(node, path, f"{node.value!r} is not a finite number")
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 1e300:
            raise self.fail(node, path, f"{node.value!r} is too large")
        return value


def load_source(path: str | Path) -> Source:
    """Read a YAML file into a :class:`Source`; raise :class:`SpecError` on any problem."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError([SpecIssue(file, 0, 0, "", "file not found")]) from None
    except (OSError, ValueError) as exc:  # ValueError: not UTF-8, or a NUL byte in the path
        raise SpecError([SpecIssue(file, 0, 0, "", f"cannot read file: {exc}")]) from None
    return parse_source(text, file)


def parse_source(text: str, file: str = "<string>") -> Source:
    """Parse YAML text into a :class:`Source`."""
    builder = _Builder(file)
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (0, 0)
        problem = exc.problem or exc.context or "invalid YAML"
        if exc.problem and exc.context and exc.context_mark and exc.context_mark is not mark:
            cm = exc.context_mark
            problem += f" ({exc.context} at line {cm.line + 1}, column {cm.column + 1})"
        raise SpecError([SpecIssue(file, line, col, "", f"YAML syntax error: {problem}")]) from None
    except yaml.reader.ReaderError as exc:  # a control character: located by its offset in the text
        line = text.count("\n", 0, exc.position) + 1
        col = exc.position - text.rfind("\n", 0, exc.position)
        problem = f"character #x{exc.character:04x} is not allowed in YAML; remove it"
        raise SpecError([SpecIssue(file, line, col, "", problem)]) from None
    except yaml.YAMLError as exc:
        raise SpecError([SpecIssue(file, 0, 0, "", f"YAML error: {exc}")]) from None
    except RecursionError:
        raise _too_deep(text, file) from None
    if node is None:
        raise SpecError([SpecIssue(file, 1, 1, "", "the file is empty")])
    try:
        data = builder.build(node, ())
    except RecursionError:
        raise SpecError([SpecIssue(file, 0, 0, "", f"nesting is deeper than {MAX_DEPTH} levels")]) from None
    if not isinstance(data, dict):
        raise builder.fail(node, (), "the top level must be a mapping of keys to values")
    return Source(file, data, builder.positions)


def _too_deep(text: str, file: str) -> SpecError:
    """Nesting too deep for the (recursive) composer: located at the first level past MAX_DEPTH.

    PyYAML's event parser keeps its own stack, so streaming events finds the place without recursion.
    """
    message = f"nesting is deeper than {MAX_DEPTH} levels"
    depth = 0
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                mark = event.start_mark
                if depth > MAX_DEPTH + 1 and mark is not None:  # the top-level mapping is depth 1, at path ()
                    return SpecError([SpecIssue(file, mark.line + 1, mark.column + 1, "", message)])
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
    except yaml.YAMLError:
        pass
    return SpecError([SpecIssue(file, 0, 0, "", message)])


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
        return f"unknown {what} '{tag}'{did_you_mean(tag, tags)}; choose from {', '.join(tags)}"
    if kind == "union_tag_not_found":
        what = str(ctx.get("discriminator", "kind")).strip("'")
        return f"required key '{what}' is missing"
    if kind in {"literal_error", "enum"}:
        got = error.get("input")
        return f"{msg} (got {got!r})" if got is not None and "got" not in msg else msg
    if kind.endswith("_type") or kind.endswith("_parsing"):
        return f"{msg} (got {error.get('input')!r})"
    if msg.startswith("Value error, "):
        return msg[len("Value error, ") :]
    if msg.startswith("Assertion failed, "):
        return msg[len("Assertion failed, ") :]
    return msg


def validate(model: type[M], source: Source) -> M:
    """Validate ``source.data`` against a pydantic model; map errors to file positions."""
    try:
        return model.model_validate(source.data)
    except ValidationError as exc:
        messages: dict[PathKey, list[str]] = {}
        for err in exc.errors(include_url=False):
            path = _error_path(err, source.data)
            message = _message(err)
            if message not in messages.setdefault(path, []):
                messages[path].append(message)
        # a union reports every member; where a deeper error explains a value, drop the shallow one
        specific = {
            path: found
            for path, found in messages.items()
            if not any(len(other) > len(path) and other[: len(path)] == path for other in messages)
        }
        raise SpecError(source.issue(path, _join_union(found)) for path, found in specific.items()) from None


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
