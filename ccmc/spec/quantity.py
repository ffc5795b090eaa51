"""Numbers with optional units in spec files: mm and rad, degrees only when written.

A quantity is read by a tokenizer, not by one backtracking regular expression: each token
is one anchored match that cannot fail after consuming characters, so reading is linear in
the text's length (and text longer than ``MAX_QUANTITY_CHARS`` is refused without reading).
The grammar, spaces allowed between tokens::

    [+|-] [number] [*] [pi] [/ number] [unit]       (a number or pi must be there)
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ccmc.limits import MAX_QUANTITY_CHARS, MAX_SPEC_NUMBER

LENGTH_UNITS = {"mm": 1.0}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}

_TOKEN = re.compile(r"(?P<num>(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)|(?P<word>[A-Za-z]+)|(?P<op>[-+*/])")
_NON_FINITE = {"inf", "infinity", "nan"}
_WORD = re.compile(r"[A-Za-z0-9_]+")


@dataclass
class _Parts:
    sign: str | None = None
    num: str | None = None
    star: bool = False
    pi: bool = False
    den: str | None = None
    unit: str | None = None


def _tokens(text: str) -> list[tuple[str, str]] | None:
    """(kind, text) tokens of ``text``, or None when a character starts no token."""
    out: list[tuple[str, str]] = []
    pos, end = 0, len(text)
    while True:
        while pos < end and text[pos].isspace():
            pos += 1
        if pos == end:
            return out
        m = _TOKEN.match(text, pos)
        if m is None:
            return None
        kind = m.lastgroup
        assert kind is not None
        out.append((kind, m.group()))
        pos = m.end()


def _scan(text: str) -> _Parts | None:
    """The parts of a quantity, or None when ``text`` does not follow the grammar."""
    if len(text) > MAX_QUANTITY_CHARS:
        return None
    tokens = _tokens(text)
    if tokens is None:
        return None
    parts = _Parts()
    i, n = 0, len(tokens)

    def at(kind: str, value: str | None = None) -> bool:
        return i < n and tokens[i][0] == kind and (value is None or tokens[i][1] == value)

    if at("op", "+") or at("op", "-"):
        parts.sign = tokens[i][1]
        i += 1
    if at("num"):
        parts.num = tokens[i][1]
        i += 1
    if at("op", "*"):
        parts.star = True
        i += 1
    if at("word", "pi"):
        parts.pi = True
        i += 1
    if at("op", "/"):
        i += 1
        if not at("num"):
            return None
        parts.den = tokens[i][1]
        i += 1
    if at("word"):
        parts.unit = tokens[i][1]
        i += 1
    if i != n or not (parts.num or parts.pi):
        return None
    return parts


def _is_non_finite_text(text: str) -> bool:
    """'inf', '-.inf', 'NaN', '+infinity' ...: written to mean a non-finite number."""
    if len(text) > MAX_QUANTITY_CHARS:
        return False
    rest = text.lstrip()
    rest = rest[1:].lstrip() if rest[:1] in ("+", "-") else rest
    rest = rest[1:] if rest[:1] == "." else rest
    word = _WORD.match(rest)
    return word is not None and word.group().lower() in _NON_FINITE


def looks_like_quantity(text: str) -> bool:
    """True when ``text`` is meant as a number: digits or ``pi`` with an optional unit, or inf/nan."""
    return _is_non_finite_text(text) or _scan(text) is not None


def _show(value: str) -> str:
    return repr(value) if len(value) <= 40 else repr(value[:37]) + "..."


def parse_quantity(value: float | int | str, kind: str) -> float:
    """Value in ccmc units (mm for ``kind='length'``, rad for ``kind='angle'``).

    Accepts a plain number (already mm or rad), or text such as ``"-31 deg"``,
    ``"pi/2"``, ``"-pi"``, ``"0.5 pi rad"``, ``"-165.464 mm"``. The result is finite and at
    most ``ccmc.limits.MAX_SPEC_NUMBER`` in magnitude. Raises ``ValueError`` with a message
    that says what is allowed.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ValueError(f"expected a number, got {_show(repr(value))}")
    if isinstance(value, int):
        shown = str(value) if value.bit_length() < 64 else "the integer"
        out = float(value) if abs(value) <= MAX_SPEC_NUMBER else math.inf
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{value!r} is not a finite number")
        shown, out = repr(value), value
    else:
        shown = _show(value)
        out = _parse_text(value, kind, shown)
    if not math.isfinite(out) or abs(out) > MAX_SPEC_NUMBER:
        raise ValueError(f"{shown} is too large: numbers must be finite and at most {MAX_SPEC_NUMBER:g} in magnitude")
    return out


def _parse_text(value: str, kind: str, shown: str) -> float:
    if _is_non_finite_text(value):
        raise ValueError(f"{shown} is not a finite number")
    parts = _scan(value)
    if parts is None or (parts.star and not (parts.num and parts.pi)):
        raise ValueError(f"cannot read {shown} as a number; write e.g. 12.5, '-31 deg', 'pi/2' or '-165.464 mm'")
    if parts.pi and kind == "length":
        raise ValueError(f"{shown}: pi makes sense only for angles")
    out = float(parts.num) if parts.num else 1.0
    if parts.pi:
        out *= math.pi
    if parts.den:
        den = float(parts.den)
        if den == 0:
            raise ValueError(f"{shown} divides by zero")
        out /= den  # may overflow to inf (a huge numerator over a tiny den): refused by the caller
    if parts.sign == "-":
        out = -out
    if parts.unit is not None:
        units = LENGTH_UNITS if kind == "length" else ANGLE_UNITS
        if parts.unit not in units:
            what = "a length" if kind == "length" else "an angle"
            raise ValueError(f"unit {_show(parts.unit)} is not allowed for {what}; use {', '.join(units)}")
        out *= units[parts.unit]
    return out
