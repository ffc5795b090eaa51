"""YAML events to plain data, with the line and column of every value.

PyYAML's *parser* (libyaml's C parser when PyYAML has it, else the pure-Python one) turns
the text into events; this module builds plain Python data (dict, list, str, int, float,
bool, None) from them with an explicit stack, so that:

- no tag can construct an object: only the standard scalar, sequence and mapping tags are
  read, every other tag is refused where it appears;
- nesting is checked when a collection starts (deeper than ``MAX_SPEC_DEPTH``: refused at
  its first level too deep, with no recursion anywhere), list and mapping lengths when an
  entry is added (``MAX_LIST_ITEMS``), the number of values (aliases expanded) against a
  budget (``MAX_SPEC_VALUES``) before an alias is copied;
- numbers are checked while they are read: at most ``MAX_SPEC_NUMBER_CHARS`` characters, finite,
  at most ``MAX_SPEC_NUMBER`` in magnitude;
- YAML 1.2 numbers with an exponent and no point or no exponent sign (``1e-9``, ``2.5e3``),
  which YAML 1.1 reads as text, are numbers.

Messages of this module never quote the text of the file (a file that is not a ccmc file
may be read through a wrong ``extend``): they say what is wrong and where.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import yaml
from yaml.events import (
    AliasEvent,
    DocumentEndEvent,
    DocumentStartEvent,
    MappingEndEvent,
    MappingStartEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
    StreamEndEvent,
    StreamStartEvent,
)

from ccmc.limits import MAX_LIST_ITEMS, MAX_SPEC_DEPTH, MAX_SPEC_NUMBER, MAX_SPEC_NUMBER_CHARS, MAX_SPEC_VALUES

PathKey = tuple[str | int, ...]
Position = tuple[int, int]

_YAML = "tag:yaml.org,2002:"
_STR, _INT, _FLOAT, _BOOL, _NULL = (_YAML + t for t in ("str", "int", "float", "bool", "null"))
_MAP, _SEQ, _MERGE = _YAML + "map", _YAML + "seq", _YAML + "merge"
_TOO_DEEP = f"nesting is deeper than {MAX_SPEC_DEPTH} levels (ccmc.limits.MAX_SPEC_DEPTH)"
_NAMED_TAG = re.compile(r"tag:yaml\.org,2002:[A-Za-z0-9/_.:-]{1,40}")

HAS_LIBYAML = hasattr(yaml, "CSafeLoader")
"""True when PyYAML has libyaml's C parser (its wheels do); else the pure-Python one is used."""


def _with_yaml12_floats(base: type) -> type:
    loader = type("_Loader", (base,), {})
    loader.add_implicit_resolver(  # type: ignore[attr-defined]
        _FLOAT, re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"), list("-+.0123456789")
    )
    return loader


C_LOADER: type | None = _with_yaml12_floats(yaml.CSafeLoader) if HAS_LIBYAML else None
PY_LOADER: type = _with_yaml12_floats(yaml.SafeLoader)


class ComposeError(Exception):
    """A problem at ``mark`` (0-based line and column, as PyYAML's marks)."""

    def __init__(self, message: str, line: int, column: int, path: PathKey = ()) -> None:
        super().__init__(message)
        self.message, self.line, self.column, self.path = message, line, column, path


@dataclass
class Budget:
    """What is left to read for one spec (a robot file and the files it extends share one)."""

    bytes: int
    values: int = MAX_SPEC_VALUES


@dataclass
class _Anchor:
    value: Any
    positions: list[tuple[PathKey, Position]]
    """Positions of the values below it, relative to it."""
    values: int
    depth: int
    done: bool = False


class _Open:
    """A list or mapping being read."""

    __slots__ = ("anchor", "first", "is_map", "key", "path", "start", "value")

    def __init__(self, path: PathKey, is_map: bool, anchor: str | None, start: int, first: int) -> None:
        self.path = path
        self.value: Any = {} if is_map else []
        self.is_map = is_map
        self.key: str | None = None
        self.anchor = anchor
        self.start = start  # index in the positions list of this collection's own entry
        self.first = first  # values count when it started


def tag_message(tag: str) -> str:
    """Message for a refused tag; names only the standard ones (``!!python/...``), never a local tag's text."""
    shown = "'!!" + tag[len(_YAML) :] + "'" if _NAMED_TAG.fullmatch(tag) else "(a local or unknown tag)"
    return f"unsupported YAML tag {shown}; only plain mappings, lists, numbers, strings and booleans are allowed"


_DECIMAL = re.compile(r"[-+]?(?:[1-9][0-9]*|0)(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?\Z")
"""Numbers that int() or float() read exactly as PyYAML's constructors do (no octal, _ or :)."""
_RESOLVED_CACHE = 4096


def _node(tag: str, event: Any) -> yaml.ScalarNode:
    return yaml.ScalarNode(tag, event.value, event.start_mark, event.end_mark)


class Composer:
    """Builds plain data from the events of ``loader`` (a PyYAML loader made on the text)."""

    def __init__(self, loader: Any, budget: Budget) -> None:
        self.loader = loader
        self.budget = budget
        self.positions: list[tuple[PathKey, Position]] = []
        self.anchors: dict[str, _Anchor] = {}
        self.values = 0
        self.key: tuple[PathKey, Position] | None = None
        """The last mapping key read: its path and position."""
        self.root: _Open | None = None
        """The top-level mapping (while it is read: the keys so far say what kind of file this is)."""
        self.resolved: dict[str, str] = {}
        """Tags of plain scalars already resolved (most values repeat: keys, small numbers)."""

    def top_keys(self) -> list[str]:
        """The top-level keys read so far (with the one whose value is being read)."""
        if self.root is None or not self.root.is_map:
            return []
        return [*self.root.value, *([self.root.key] if self.root.key is not None else [])]

    # -- errors ---------------------------------------------------------------------------
    def _fail(self, event: Any, message: str, path: PathKey = (), at_node: bool = False) -> ComposeError:
        """An error at the entry of ``path`` (its key, like every issue), or at the event itself."""
        if not at_node and self.key is not None and self.key[0] == path:
            line, column = self.key[1]
            return ComposeError(message, line - 1, column - 1, path)
        mark = event.start_mark
        return ComposeError(message, mark.line, mark.column, path)

    def _count(self, event: Any, n: int, path: PathKey, alias: bool = False) -> None:
        self.values += n
        if self.values > self.budget.values:
            shared = ", with the files this one extends" if self.budget.values < MAX_SPEC_VALUES else ""
            why = "; aliases expand too far" if alias else ""
            message = f"more than {MAX_SPEC_VALUES} keys and values (ccmc.limits.MAX_SPEC_VALUES{shared}){why}"
            raise self._fail(event, message, path)

    # -- scalars --------------------------------------------------------------------------
    def _scalar(self, event: Any, path: PathKey, at_node: bool = False) -> Any:
        tag = event.tag
        implicit = event.implicit
        value = event.value
        if tag is None and not implicit[0]:  # quoted or a block scalar: text
            return value
        if tag is None or tag == "!":
            tag = self.resolved.get(value) if tag is None else None
            if tag is None:
                tag = self.loader.resolve(yaml.ScalarNode, value, implicit)
                if event.tag is None and len(self.resolved) < _RESOLVED_CACHE and len(value) < 64:
                    self.resolved[value] = tag
        if tag == _STR:
            return value
        if tag == _NULL:
            return None
        if tag == _BOOL:
            out = self.loader.bool_values.get(value.lower())
            if out is None:
                raise self._fail(event, "cannot read this value as a boolean (true or false)", path, at_node)
            return out
        if tag in (_INT, _FLOAT):
            return self._number(event, tag, value, path, at_node)
        if tag == _MERGE:
            raise self._fail(event, "merge keys (<<) are not supported; write the entries out", path, at_node)
        if implicit[0] and tag == _YAML + "timestamp":
            raise self._fail(event, "this value reads as a YAML date or time; quote it if it is text", path, at_node)
        if implicit[0] and tag == _YAML + "value":
            raise self._fail(event, "'=' alone is not a value; quote it if it is text", path, at_node)
        raise self._fail(event, tag_message(tag), path, at_node)

    def _number(self, event: Any, tag: str, value: str, path: PathKey, at_node: bool) -> Any:
        what = "an integer" if tag == _INT else "a number"
        if len(value) > MAX_SPEC_NUMBER_CHARS:
            message = f"a number of more than {MAX_SPEC_NUMBER_CHARS} characters (ccmc.limits.MAX_SPEC_NUMBER_CHARS)"
            raise self._fail(event, message, path, at_node)
        try:
            if tag == _INT:
                out = int(value) if _DECIMAL.match(value) else self.loader.construct_yaml_int(_node(tag, event))
            else:
                out = float(value) if _DECIMAL.match(value) else self.loader.construct_yaml_float(_node(tag, event))
        except (ValueError, OverflowError, LookupError):  # '!!float ""' -> IndexError, '!!int x' -> ValueError
            raise self._fail(event, f"cannot read this value as {what}", path, at_node) from None
        if isinstance(out, float) and math.isnan(out):
            raise self._fail(event, "not a number (.nan) is refused; write a finite number", path, at_node)
        if isinstance(out, float) and math.isinf(out) and value.strip().lstrip("+-").lower() == ".inf":
            raise self._fail(event, "infinity (.inf) is refused; write a finite number", path, at_node)
        if not abs(out) <= MAX_SPEC_NUMBER:
            message = f"this number is too large: numbers must be at most {MAX_SPEC_NUMBER:g} in magnitude"
            raise self._fail(event, message, path, at_node)
        return out

    def _key(self, event: Any, path: PathKey) -> str:
        if isinstance(event, ScalarEvent):
            value = self._scalar(event, path, at_node=True)
            if event.anchor is not None:
                self._anchor_scalar(event, value)
            return str(value)
        if isinstance(event, AliasEvent):
            anchor = self.anchors.get(event.anchor or "")
            if anchor is not None and anchor.done and not isinstance(anchor.value, dict | list):
                return str(anchor.value)
        raise self._fail(event, "mapping keys must be plain names", path, True)

    def _anchor_scalar(self, event: Any, value: Any) -> None:
        if event.anchor in self.anchors:
            raise self._fail(event, "an anchor name is used twice; rename one")
        self.anchors[event.anchor] = _Anchor(value, [], 1, 0, done=True)

    # -- the document ---------------------------------------------------------------------
    def compose(self) -> tuple[Any, dict[PathKey, Position]] | None:
        """(data, positions) of the one document of the stream, or None if it has none."""
        get = self.loader.get_event
        event = get()
        if not isinstance(event, StreamStartEvent):
            raise self._fail(event, "not a YAML stream")
        event = get()
        if isinstance(event, StreamEndEvent):
            return None
        if not isinstance(event, DocumentStartEvent):
            raise self._fail(event, "expected a YAML document")
        data = self._document(get)
        event = get()
        if not isinstance(event, DocumentEndEvent):
            raise self._fail(event, "expected the end of the document")
        event = get()
        if isinstance(event, DocumentStartEvent):
            raise self._fail(event, "the file has more than one YAML document; keep one (remove '---')")
        if not isinstance(event, StreamEndEvent):
            raise self._fail(event, "expected the end of the file")
        positions: dict[PathKey, Position] = {}
        for path, position in self.positions:
            positions.setdefault(path, position)
        return data, positions

    def _document(self, get: Any) -> Any:
        stack: list[_Open] = []
        marks = self.positions
        add_mark = marks.append
        scalar = self._scalar
        resolved = self.resolved
        decimal = _DECIMAL.match
        limit = self.budget.values
        top: _Open | None = None
        while True:
            event = get()
            cls = type(event)
            # the path of the value this event starts (or the key it is)
            if top is None:
                path: PathKey = ()
            elif top.is_map:
                if top.key is None:
                    if cls is not MappingEndEvent:
                        self._add_key(top, event)
                        continue
                    path = top.path
                else:
                    path = (*top.path, top.key)
            else:
                path = (*top.path, len(top.value))
                if len(top.value) >= MAX_LIST_ITEMS and cls is not SequenceEndEvent:
                    message = f"a list of more than {MAX_LIST_ITEMS} entries (ccmc.limits.MAX_LIST_ITEMS)"
                    raise self._fail(event, message, top.path, True)

            if cls is ScalarEvent:
                self.values += 1
                if self.values > limit:
                    self._count(event, 0, path)
                if len(path) > MAX_SPEC_DEPTH:
                    raise self._fail(event, _TOO_DEEP, path)
                mark = event.start_mark
                add_mark((path, (mark.line + 1, mark.column + 1)))
                value = event.value
                if event.tag is not None or event.anchor is not None:
                    value = scalar(event, path)
                    if event.anchor is not None:
                        self._anchor_scalar(event, value)
                elif event.implicit[0]:  # plain: most are text or short decimal numbers
                    tag = resolved.get(value)
                    if tag == _FLOAT and len(value) < 40 and decimal(value):
                        value = float(value)
                        if not -MAX_SPEC_NUMBER <= value <= MAX_SPEC_NUMBER:
                            value = scalar(event, path)  # (to say why)
                    elif tag == _INT and len(value) < 40 and decimal(value):
                        value = int(value)
                        if not -MAX_SPEC_NUMBER <= value <= MAX_SPEC_NUMBER:
                            value = scalar(event, path)
                    elif tag != _STR:
                        value = scalar(event, path)
            elif cls is MappingStartEvent or cls is SequenceStartEvent:
                self._count(event, 1, path)
                if len(path) > MAX_SPEC_DEPTH:
                    raise self._fail(event, _TOO_DEEP, path)
                is_map = cls is MappingStartEvent
                tag = event.tag
                if tag is not None and tag != "!" and tag != (_MAP if is_map else _SEQ):
                    raise self._fail(event, tag_message(tag), path)
                if event.anchor is not None:
                    if event.anchor in self.anchors:
                        raise self._fail(event, "an anchor name is used twice; rename one", path)
                    self.anchors[event.anchor] = _Anchor(None, [], 0, 0)
                mark = event.start_mark
                top = _Open(path, is_map, event.anchor, len(marks), self.values)
                if not stack:
                    self.root = top
                stack.append(top)
                add_mark((path, (mark.line + 1, mark.column + 1)))
                continue
            elif cls is MappingEndEvent or cls is SequenceEndEvent:
                assert top is not None
                stack.pop()
                value = top.value
                if top.anchor is not None:
                    self._close_anchor(top)
                top = stack[-1] if stack else None
            elif cls is AliasEvent:
                value = self._alias(event, path)
            else:
                raise self._fail(event, "unexpected YAML event")
            # add the finished value to its parent
            if top is None:
                return value
            if top.is_map:
                top.value[top.key] = value
                top.key = None
            else:
                top.value.append(value)

    def _add_key(self, top: _Open, event: Any) -> None:
        """Read the key of the next entry of the mapping ``top`` (a key counts as a value)."""
        self._count(event, 1, top.path)
        if type(event) is ScalarEvent and event.tag is None and event.anchor is None:
            key = event.value  # a plain or quoted name (the common case), else as any scalar
            if event.implicit[0] and self.resolved.get(key) != _STR:
                key = self._key(event, top.path)
        else:
            key = self._key(event, top.path)
        if key in top.value:
            raise self._fail(event, "duplicate key; each key may appear once", (*top.path, key), True)
        if len(top.value) >= MAX_LIST_ITEMS:
            message = f"a mapping of more than {MAX_LIST_ITEMS} entries (ccmc.limits.MAX_LIST_ITEMS)"
            raise self._fail(event, message, top.path, True)
        top.key = key
        mark = event.start_mark
        self.key = ((*top.path, key), (mark.line + 1, mark.column + 1))
        self.positions.append(self.key)

    def _close_anchor(self, closed: _Open) -> None:
        anchor = self.anchors[closed.anchor]  # type: ignore[index]
        n = len(closed.path)
        below = self.positions[closed.start + 1 :]
        anchor.value = closed.value
        anchor.positions = [(p[n:], pos) for p, pos in below]
        anchor.values = self.values - closed.first + 1
        anchor.depth = max((len(p) for p, _ in anchor.positions), default=0)
        anchor.done = True

    def _alias(self, event: Any, path: PathKey) -> Any:
        anchor = self.anchors.get(event.anchor)
        if anchor is None:
            raise self._fail(event, "an alias (*name) refers to no anchor (&name) before it", path)
        if not anchor.done:
            raise self._fail(event, "an alias inside the value it refers to (a cycle)", path)
        if len(path) + anchor.depth > MAX_SPEC_DEPTH:
            raise self._fail(event, _TOO_DEEP, path)
        self._count(event, anchor.values, path, alias=True)
        mark = event.start_mark
        self.positions.append((path, (mark.line + 1, mark.column + 1)))
        self.positions.extend(((*path, *rel), pos) for rel, pos in anchor.positions)
        return _copy(anchor.value)


def _copy(value: Any) -> Any:
    """A copy of plain data (at most MAX_SPEC_DEPTH deep), so that no two places share a list or dict."""
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value
