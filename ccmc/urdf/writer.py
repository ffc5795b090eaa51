"""The robot file writer: a :class:`RobotDraft` as YAML text in which no value can change the structure.

Every string is a double-quoted YAML scalar in which ``"``, ``\\`` and every character a
name may not hold (control, format, surrogate, private-use, unassigned, line and
paragraph separators, and spaces other than U+0020) are escaped (``\\x85``, ``\\u2028``
...), so a scalar is one line and reads back as exactly the same text. Every number is
``repr`` of a finite float with a dot before any exponent, which YAML reads back as the
same float. Comments get the same escapes, so none can end its line. ``base`` and
``end`` (frame positions) are the only plain words written.
"""

from __future__ import annotations

import math
import unicodedata

from ccmc.urdf.draft import DraftFrame, Element, RobotDraft
from ccmc.urdf.names import escape_char, refused_char


def quote(text: str) -> str:
    """``text`` as a double-quoted YAML scalar that reads back exactly (one line)."""
    return '"' + "".join(_scalar_char(c) for c in text) + '"'


def _scalar_char(c: str) -> str:
    if " " <= c <= "~":
        return "\\" + c if c in '"\\' else c
    if c.isascii() or refused_char(c) or unicodedata.category(c) == "Zs":
        return escape_char(c)
    return c


def comment_text(text: str) -> str:
    """``text`` safe in a ``#`` comment: what a scalar escapes is escaped, so the line cannot end early."""
    return "".join(c if " " <= c <= "~" else _scalar_char(c) for c in text)


def number(x: float) -> str:
    """A finite float as YAML reads it back exactly (``repr`` with a dot before any exponent)."""
    if not math.isfinite(x):
        raise ValueError(f"a robot file cannot hold the number {x!r}")
    s = repr(float(x))
    if "e" in s and "." not in s:
        mantissa, exp = s.split("e")
        s = f"{mantissa}.0e{exp}"
    return s


def _value(v: float | str) -> str:
    return quote(v) if isinstance(v, str) else number(v)


def _element(e: Element) -> str:
    return f"{{{e.kind}: {_value(e.value)}}}"


def _line(text: str, comment: str) -> str:
    return text + (f"  # {comment_text(comment)}" if comment else "")


def _frame(f: DraftFrame) -> list[str]:
    after = f.after if f.after in ("base", "end") else quote(f.after)
    lines = [f"  {quote(f.name)}:", f"    after: {after}"]
    if f.offset:
        lines.append(f"    offset: [{', '.join(_element(e) for e in f.offset)}]")
    lines.append(f"    description: {quote(f.description)}")
    return lines


def robot_yaml(draft: RobotDraft) -> str:
    """The robot file text of ``draft`` (UTF-8 text, LF line ends, ending with one)."""
    joints = []
    for j in draft.joints:
        home = f", home: {number(j.home)}" if j.home != 0.0 else ""
        joints.append(
            _line(f"  {quote(j.name)}: {{lower: {number(j.lower)}, upper: {number(j.upper)}{home}}}", j.comment)
        )
    lines = [
        *(f"# {comment_text(h)}" for h in draft.header),
        f"name: {quote(draft.name)}",
        f"description: {quote(draft.description)}",
        "",
        "joints:",
        *joints,
        "",
        "chain:",
        *(_line(f"  - {_element(e)}", e.comment) for e in draft.chain),
        "",
        "frames:",
        *(line for f in draft.frames for line in _frame(f)),
        "",
    ]
    return "\n".join(lines)
