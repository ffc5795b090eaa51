"""Safe XML reading: a bounded read of a regular file, expat with every DOCTYPE refused, located errors.

A hostile file must end in a :class:`SpecError` with its file:line:col, quickly and in bounded
memory, whatever its bytes. So:

- only a regular file is opened (a FIFO is opened non-blocking and refused, so it cannot
  block; a device, a socket or a directory is refused), and at most ``limit + 1`` bytes are
  read from it (``/dev/zero`` behind a symlink included);
- the text must be UTF-8 (or its ASCII subset): expat is told so, which makes it ignore an
  ``encoding="..."`` declaration, and any other declared encoding is refused at the
  declaration, as are UTF-16 and UTF-32 byte-order marks;
- a DOCTYPE is refused where it starts, so no entity (internal, external, parameter,
  billion laughs) is ever declared; only XML's five predefined entities and character
  references are expanded;
- elements are counted and their nesting bounded (:data:`ccmc.limits.MAX_URDF_ELEMENTS`,
  :data:`ccmc.limits.MAX_URDF_DEPTH`), and before expat runs, the ``=`` signs between two
  ``<`` are counted (:data:`ccmc.limits.MAX_URDF_ATTRIBUTES`): expat hands every attribute
  of an element over at once, so that count bounds the memory of one start tag;
- a *schema* says which elements and attributes to keep; everything else is parsed, counted
  and dropped, so memory follows what is kept, not the file.
"""

from __future__ import annotations

import gc
import os
import stat
from collections.abc import Collection, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ccmc.errors import SpecError, SpecIssue
from ccmc.limits import MAX_URDF_ATTRIBUTES, MAX_URDF_DEPTH, MAX_URDF_ELEMENTS
from ccmc.urdf.names import shown

Schema = Mapping[str, Mapping[str, Collection[str]]]
"""Which elements to keep: ``schema[parent_tag][child_tag]`` is the set of attribute names kept
of such a child ("" is the document, the parent of the root; a child tag ``"*"`` keeps any
other child, without attributes). Children of kept elements that the schema does not name
are dropped with everything inside them."""

_UTF8_NAMES = ("utf-8", "utf8", "us-ascii", "ascii")
_WIDE_MARKS = (
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\xfe\xff", "UTF-16"),
    (b"\xff\xfe", "UTF-16"),
    (b"\x00<", "UTF-16"),
    (b"<\x00", "UTF-16"),
)
_CHUNK = 1 << 20
_NOTHING: Mapping[str, Collection[str]] = {}


@dataclass(slots=True)
class XmlElement:
    """One kept XML element: its tag, kept attributes and the 1-based line and column of its start tag."""

    tag: str
    attrib: dict[str, str]
    line: int
    column: int
    children: list[XmlElement] = field(default_factory=list)

    def child(self, tag: str) -> XmlElement | None:
        """The first child with ``tag``, or None."""
        return next((c for c in self.children if c.tag == tag), None)


def _fail(file: str, line: int, column: int, message: str) -> SpecError:
    return SpecError([SpecIssue(file, line, column, "", message)])


@contextmanager
def paused_gc() -> Iterator[None]:
    """No cyclic garbage collection inside (the trees built here hold no cycles).

    Building tens of thousands of small objects otherwise triggers collections whose cost
    grows with the objects alive: quadratic time on a large file.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def read_bytes(path: str | Path, limit: int, kind: str = "file") -> bytes:
    """The bytes of the regular file ``path`` (at most ``limit``); :class:`SpecError` otherwise.

    ``kind`` names the file in messages ("URDF file"). Nothing of the file is echoed.
    """
    file = str(path)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise _fail(file, 0, 0, "file not found") from None
    except OSError as exc:
        raise _fail(file, 0, 0, f"cannot open the {kind}: {exc.strerror or exc}") from None
    except (ValueError, UnicodeError) as exc:  # a NUL byte, an unencodable character
        raise _fail(file, 0, 0, f"cannot use {shown(file)} as a file name: {exc}") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise _fail(file, 0, 0, f"is a directory; give the path of a {kind}")
        if not stat.S_ISREG(info.st_mode):
            what = _special_kind(info.st_mode)
            raise _fail(file, 0, 0, f"is not a regular file ({what}); give the path of a {kind}")
        if info.st_size > limit:
            raise _fail(file, 0, 0, _too_large(limit, kind))
        chunks: list[bytes] = []
        left = limit + 1
        while left > 0:
            chunk = os.read(fd, min(left, _CHUNK))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        if left <= 0:
            raise _fail(file, 0, 0, _too_large(limit, kind))
        return b"".join(chunks)
    except OSError as exc:
        raise _fail(file, 0, 0, f"cannot read the {kind}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def _too_large(limit: int, kind: str) -> str:
    return f"the {kind} is larger than {limit} bytes, the most ccmc reads (ccmc.limits.MAX_URDF_BYTES)"


def _special_kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a special file"


def parse_xml(
    data: bytes,
    file: str = "<urdf>",
    schema: Schema | None = None,
    *,
    max_elements: int = MAX_URDF_ELEMENTS,
    max_depth: int = MAX_URDF_DEPTH,
    max_attributes: int = MAX_URDF_ATTRIBUTES,
) -> XmlElement:
    """The root element of UTF-8 XML ``data``; DOCTYPE, entities and other encodings are refused.

    ``schema`` None keeps every element with every attribute. Raises :class:`SpecError` with
    the file:line:col of the problem.
    """
    for mark, name in _WIDE_MARKS:
        if data.startswith(mark):
            raise _fail(file, 1, 1, f"the file is {name}; save it as UTF-8")
    _check_attribute_counts(data, file, max_attributes)
    parser = expat.ParserCreate("utf-8", None, None)  # no interning: names do not accumulate
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    document = XmlElement("", {}, 0, 0)
    # per open element: (the element, the schema of its children; None: keep all) or None (dropped)
    stack: list[tuple[XmlElement, Mapping[str, Collection[str]] | None] | None] = [
        (document, None if schema is None else schema.get("", _NOTHING))
    ]
    push, pop = stack.append, stack.pop
    count = 0

    def refuse(message: str) -> None:
        raise _RefusedError(message, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)

    def declaration(version: str | None, encoding: str | None, standalone: int) -> None:
        if encoding is not None and encoding.strip().lower() not in _UTF8_NAMES:
            refuse(f'encoding {shown(encoding)} is not supported; save the file as UTF-8 and declare encoding="UTF-8"')

    def start(tag: str, attrib: dict[str, str]) -> None:
        nonlocal count
        count += 1
        if count > max_elements:
            refuse(f"more than {max_elements} elements, the most ccmc reads (ccmc.limits.MAX_URDF_ELEMENTS)")
        if len(stack) > max_depth:
            refuse(f"elements nested deeper than {max_depth} levels (ccmc.limits.MAX_URDF_DEPTH)")
        top = stack[-1]
        if top is None:
            push(None)
            return
        parent, rules = top
        if rules is None:
            element = XmlElement(tag, attrib, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)
            parent.children.append(element)
            push((element, None))
            return
        names = rules.get(tag)
        if names is None:
            names = rules.get("*")
            if names is None:
                push(None)
                return
        kept = {k: attrib[k] for k in names if k in attrib}
        element = XmlElement(tag, kept, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)
        parent.children.append(element)
        push((element, schema.get(tag, _NOTHING)))  # type: ignore[union-attr]

    def end(tag: str) -> None:
        pop()

    parser.XmlDeclHandler = declaration
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = lambda *args: refuse(
        "a DOCTYPE is not allowed in a URDF (its entities could expand without bound); remove it"
    )
    parser.EntityDeclHandler = lambda *args: refuse("an ENTITY declaration is not allowed in a URDF; remove it")
    parser.ExternalEntityRefHandler = lambda *args: refuse(  # type: ignore[assignment]
        "an external entity is not allowed in a URDF; remove it"
    )
    try:
        with paused_gc():
            parser.Parse(data, True)
    except _RefusedError as exc:
        raise _fail(file, exc.line, exc.column, str(exc)) from None
    except expat.ExpatError as exc:
        message = expat.ErrorString(exc.code) if exc.code else str(exc)
        raise _fail(file, exc.lineno, exc.offset + 1, f"XML syntax error: {message}") from None
    except (LookupError, ValueError, OverflowError) as exc:  # a backstop: expat's own refusals
        line, column = parser.CurrentLineNumber, parser.CurrentColumnNumber + 1
        raise _fail(file, line, column, f"cannot read the XML: {type(exc).__name__}") from None
    if not document.children:  # pragma: no cover - expat refuses a document without an element
        raise _fail(file, 1, 1, "the file has no XML element")
    return document.children[0]


class _RefusedError(Exception):
    def __init__(self, message: str, line: int, column: int) -> None:
        super().__init__(message)
        self.line, self.column = line, column


def _check_attribute_counts(data: bytes, file: str, limit: int) -> None:
    """Refuse more than ``limit`` ``=`` between two ``<`` (no start tag can hold more attributes).

    An attribute value cannot hold ``<``, so every start tag lies between two of them. Only
    when the whole file has more ``=``: per 1 MiB chunk, the positions of ``<`` and ``=``
    (numpy), each ``=`` counted in the gap it falls in; a few ms a MiB, memory per chunk.
    """
    if data.count(b"=") <= limit:
        return
    carry = 0  # '=' since the last '<' of the chunks before
    segment_start = 0  # offset of that '<'
    for offset in range(0, len(data), _CHUNK):
        chunk = np.frombuffer(data, np.uint8, count=min(_CHUNK, len(data) - offset), offset=offset)
        equals = np.flatnonzero(chunk == 61)  # '='
        opens = np.flatnonzero(chunk == 60)  # '<'
        if equals.size == 0:
            if opens.size:
                carry, segment_start = 0, offset + int(opens[-1])
            continue
        counts = np.bincount(np.searchsorted(opens, equals), minlength=opens.size + 1)
        counts[0] += carry  # the gap before the chunk's first '<' continues the carried one
        worst = int(np.argmax(counts))
        if int(counts[worst]) > limit:
            raise _too_many_equals(data, file, limit, segment_start if worst == 0 else offset + int(opens[worst - 1]))
        carry = int(counts[-1])
        if opens.size:
            segment_start = offset + int(opens[-1])


def _too_many_equals(data: bytes, file: str, limit: int, at: int) -> SpecError:
    line = data.count(b"\n", 0, at) + 1
    column = at - (data.rfind(b"\n", 0, at) + 1) + 1
    return _fail(
        file,
        line,
        column,
        f"more than {limit} '=' before the next '<' (an element with more than {limit} attributes?); "
        "ccmc reads at most that many (ccmc.limits.MAX_URDF_ATTRIBUTES)",
    )
