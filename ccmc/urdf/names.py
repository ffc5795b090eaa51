"""Names in a URDF import: which are accepted, how they appear in messages, their ccmc names.

A robot, link or joint name (and ``--name``) is any text of 1 to
:data:`ccmc.limits.MAX_URDF_VALUE_CHARS` characters without control, format, surrogate,
private-use or unassigned characters or line and paragraph separators: those cannot be
shown in a message or a comment without being mistaken for something else. Everything
else (spaces, quotes, ``#``, ``:``, ``{``, any script) is accepted, and the robot file
writer quotes it. A joint's ccmc name is its URDF name with every character other than
``A-Z a-z 0-9 _ -`` replaced by ``_`` (and a prefix where the result would read as a
number or a reserved word).
"""

from __future__ import annotations

import difflib
import re
import unicodedata
from collections.abc import Collection

from ccmc.limits import MAX_URDF_VALUE_CHARS
from ccmc.spec.quantity import looks_like_quantity

CCMC_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
"""A ccmc joint or frame name (fullmatch)."""
PLAIN = re.compile(r"[A-Za-z0-9_.+\-/]+")
"""Text shown as it is in a generated comment (fullmatch); anything else is quoted there."""
RESERVED = ("joints", "base", "end")
"""Names a ccmc joint or frame cannot have (joint space; frame positions)."""

_REFUSED = {
    "Cc": "a control character",
    "Cf": "a format character",
    "Cs": "a surrogate",
    "Co": "a private-use character",
    "Cn": "an unassigned character",
    "Zl": "a line separator",
    "Zp": "a paragraph separator",
}
_SHOWN_CHARS = 64
_LISTED = 20
_SUGGESTED_FROM = 300


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a robot, link or joint name (a phrase after "'x' "), or None."""
    if not name:
        return "is empty"
    if len(name) > MAX_URDF_VALUE_CHARS:
        return (
            f"is {len(name)} characters long; names have at most {MAX_URDF_VALUE_CHARS} "
            "(ccmc.limits.MAX_URDF_VALUE_CHARS)"
        )
    if name.isprintable():  # (C speed) no character of a category below, nor any space but U+0020
        return None
    for i, ch in enumerate(name):
        what = _REFUSED.get(unicodedata.category(ch))
        if what is not None:
            return f"contains {what} (U+{ord(ch):04X}) at position {i + 1}; names must be printable text"
    return None


def refused_char(ch: str) -> bool:
    """True for a character a name cannot hold (and that a message or comment must escape)."""
    return unicodedata.category(ch) in _REFUSED


def escape_char(ch: str) -> str:
    """``\\xHH``, ``\\uHHHH`` or ``\\UHHHHHHHH``: the escape of ``ch`` in YAML, JSON-like and Python text."""
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    if code < 0x10000:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def shown(text: str, limit: int = _SHOWN_CHARS, quote: str = "'") -> str:
    """``text`` for a message: in ``'...'``, unprintable characters escaped, cut after ``limit``."""
    body = text[:limit]
    out = "".join(escape_char(c) if refused_char(c) or c in "\\" + quote else c for c in body)
    more = f"... ({len(text)} characters)" if len(text) > limit else ""
    return f"{quote}{out}{more}{quote}"


def plain_or_shown(text: str, limit: int = _SHOWN_CHARS) -> str:
    """A name in running text: as it is when plain (``base_link``), else as :func:`shown` gives it."""
    return text if len(text) <= limit and PLAIN.fullmatch(text) else shown(text, limit)


def listing(names: Collection[str]) -> str:
    """Up to 20 names for a message, then how many more."""
    items = list(names)
    head = ", ".join(plain_or_shown(n) for n in items[:_LISTED])
    more = f", ... ({len(items) - _LISTED} more)" if len(items) > _LISTED else ""
    return (head + more) if items else "none"


def suggest(name: str, choices: Collection[str]) -> str:
    """ " (did you mean 'y'?)" for the closest of ``choices``, or ""; bounded for any input."""
    if len(name) > MAX_URDF_VALUE_CHARS:
        return ""
    pool = list(choices)
    if len(pool) > _SUGGESTED_FROM:
        pool = [c for c in pool if c[:1] == name[:1] and abs(len(c) - len(name)) <= 3][:_SUGGESTED_FROM]
    close = difflib.get_close_matches(name, pool, n=1, cutoff=0.6)
    return f" (did you mean {shown(close[0])}?)" if close else ""


def unknown(kind: str, name: str, choices: Collection[str]) -> str:
    """ "link 'x' does not exist (did you mean 'y'?); links: ...", bounded for any input."""
    return f"{kind} {shown(name)} does not exist{suggest(name, choices)}; {kind}s: {listing(choices)}"


def ccmc_name(name: str, used: set[str], prefix: str) -> str:
    """A ccmc joint or frame name for URDF ``name``, unique among ``used`` (which it joins)."""
    out = re.sub(r"[^A-Za-z0-9_\-]", "_", name)
    if not CCMC_NAME.fullmatch(out) or looks_like_quantity(out) or out in RESERVED:
        out = f"{prefix}_{out}"
    base, k = out, 2
    while out in used:
        out = f"{base}_{k}"
        k += 1
    used.add(out)
    return out
