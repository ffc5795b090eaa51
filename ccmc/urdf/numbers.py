"""Numbers in a URDF: decimal text, finite and at most :data:`ccmc.limits.MAX_URDF_NUMBER`, metres -> mm.

A URDF number is plain decimal text (``-0.25``, ``.5``, ``1e-3``): no ``nan``, ``inf``,
hexadecimal or underscores, at most :data:`ccmc.limits.MAX_URDF_VALUE_CHARS` characters an
attribute. The pattern is matched in linear time (no nested repetition).
"""

from __future__ import annotations

import decimal
import math
import re

from ccmc.limits import MAX_URDF_NUMBER, MAX_URDF_VALUE_CHARS
from ccmc.urdf.names import shown

_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
_DECIMAL = decimal.Context(prec=300, Emax=decimal.MAX_EMAX, Emin=decimal.MIN_EMIN, traps=[])
"""Exact for any text of at most 128 characters; signals (underflow) do not raise."""


def read_numbers(attr: str, text: str, count: int, example: str) -> tuple[float, ...] | str:
    """``count`` numbers from ``text``, or the message that says what is wrong with it."""
    if len(text) > MAX_URDF_VALUE_CHARS:
        return (
            f"{attr}= is {len(text)} characters long; at most {MAX_URDF_VALUE_CHARS} (ccmc.limits.MAX_URDF_VALUE_CHARS)"
        )
    parts = text.split()
    values: list[float] = []
    for part in parts if len(parts) == count else ():
        if _NUMBER.fullmatch(part) is None:
            break
        value = float(part)
        if not -MAX_URDF_NUMBER <= value <= MAX_URDF_NUMBER:  # inf (1e999) is refused here too
            return (
                f"{attr}={shown(text, quote=chr(34))} is larger than {MAX_URDF_NUMBER:g} in magnitude "
                "(ccmc.limits.MAX_URDF_NUMBER)"
            )
        values.append(value)
    if len(values) != count:
        what = f"{count} numbers separated by spaces" if count > 1 else "a number"
        return f'{attr}={shown(text, quote=chr(34))} must be {what}, e.g. "{example}"'
    return tuple(values)


def metres_to_mm(text: str) -> float:
    """Decimal text in metres -> float mm, one rounding of the exact product (0.1 m -> 100.0).

    ``text`` has passed :func:`read_numbers`; a value that underflows is 0 with its sign.
    """
    try:
        out = float(_DECIMAL.multiply(_DECIMAL.create_decimal(text), 1000))
    except (ArithmeticError, ValueError):  # pragma: no cover - read_numbers bounds the text
        out = float(text) * 1000.0
    return out if math.isfinite(out) else float(text) * 1000.0
