"""Numbers with optional units in spec files: mm and rad, degrees only when written."""

from __future__ import annotations

import math
import re

LENGTH_UNITS = {"mm": 1.0}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}

_NUMBER = r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_PATTERN = re.compile(
    rf"^\s*(?P<sign>[+-])?\s*(?P<num>{_NUMBER})?\s*(?P<star>\*)?\s*(?P<pi>pi)?"
    rf"\s*(?:/\s*(?P<den>{_NUMBER}))?\s*(?P<unit>[a-z]+)?\s*$"
)


_NON_FINITE = re.compile(r"^\s*[+-]?\s*\.?(inf|infinity|nan)\b", re.IGNORECASE)


def looks_like_quantity(text: str) -> bool:
    """True when ``text`` is meant as a number: digits or ``pi`` with an optional unit, or inf/nan."""
    m = _PATTERN.match(text)
    return bool(m and (m.group("num") or m.group("pi"))) or bool(_NON_FINITE.match(text))


def parse_quantity(value: float | int | str, kind: str) -> float:
    """Value in ccmc units (mm for ``kind='length'``, rad for ``kind='angle'``).

    Accepts a plain number (already mm or rad), or text such as ``"-31 deg"``,
    ``"pi/2"``, ``"-pi"``, ``"0.5 pi rad"``, ``"-165.464 mm"``. Raises ``ValueError`` with a
    message that says what is allowed.
    """
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got {value!r}")
    if isinstance(value, int | float):
        out = float(value)
    else:
        if _NON_FINITE.match(value):
            raise ValueError(f"{value!r} is not a finite number")
        m = _PATTERN.match(value)
        bad_star = m is not None and m.group("star") and not (m.group("num") and m.group("pi"))
        if not m or not (m.group("num") or m.group("pi")) or bad_star:
            raise ValueError(
                f"cannot read {value!r} as a number; write e.g. 12.5, '-31 deg', 'pi/2' or '-165.464 mm'"
            )
        if m.group("pi") and kind == "length":
            raise ValueError(f"{value!r}: pi makes sense only for angles")
        out = float(m.group("num")) if m.group("num") else 1.0
        if m.group("pi"):
            out *= math.pi
        if m.group("den"):
            den = float(m.group("den"))
            if den == 0:
                raise ValueError(f"{value!r} divides by zero")
            out /= den
        if m.group("sign") == "-":
            out = -out
        unit = m.group("unit")
        if unit is not None:
            units = LENGTH_UNITS if kind == "length" else ANGLE_UNITS
            if unit not in units:
                allowed = ", ".join(units)
                what = "a length" if kind == "length" else "an angle"
                raise ValueError(f"unit '{unit}' is not allowed for {what}; use {allowed}")
            out *= units[unit]
    if not math.isfinite(out):
        raise ValueError(f"{value!r} is not a finite number")
    return out
