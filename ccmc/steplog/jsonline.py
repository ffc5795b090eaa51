"""Strict JSON for one step-log line: bounded nesting, exact numbers, no duplicate keys.

Python's ``json`` accepts what a log must not contain: ``NaN`` / ``Infinity`` tokens, integers
of any length (a 5000-digit one raises an error that is no ``JSONDecodeError``), ``1e999``
(read as inf), duplicate keys (the last wins, silently), and nesting until the interpreter's
recursion limit. :func:`parse_line` refuses each with a :class:`JsonLineError` (message and
1-based column where known), and bounds the nesting before the parser runs.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

MAX_DEPTH = 16
"""Deepest nesting of arrays and objects in a log line (a step line needs 3)."""

MAX_NUMBER_CHARS = 40
"""Longest number token: ``repr`` of a double is at most 24 characters."""

MAX_INT_DIGITS = 16
"""Most digits of an integer (a step number, a format version): below 2**53."""

# A JSON string, or an unterminated one up to the end of the text; possessive, so linear
# on any input (a string that never closes cannot make the scan quadratic).
_STRING = re.compile(r'"(?:[^"\\]++|\\.?)*+"?', re.DOTALL)
_NOT_BRACKET = re.compile(r"[^\[\]{}]++")
_OPENERS = (ord("["), ord("{"))


class JsonLineError(Exception):
    """A line is not strict JSON; ``column`` is 1-based (1 when the place is not known)."""

    def __init__(self, message: str, column: int = 1) -> None:
        super().__init__(message)
        self.message = message
        self.column = column


def nesting_depth(text: str) -> int:
    """How deep arrays and objects nest in ``text`` (brackets inside strings do not count)."""
    brackets = _NOT_BRACKET.sub("", _STRING.sub("", text))
    if len(brackets) <= MAX_DEPTH:
        return len(brackets)  # an upper bound, and within the limit
    codes = np.frombuffer(brackets.encode("ascii"), dtype=np.uint8)
    steps = np.where(np.isin(codes, _OPENERS), 1, -1)
    return int(np.cumsum(steps).max(initial=0))


def parse_line(text: str) -> Any:
    """``text`` as JSON, strictly; :class:`JsonLineError` for anything a step log never holds."""
    if nesting_depth(text) > MAX_DEPTH:
        raise JsonLineError(f"arrays and objects nest deeper than {MAX_DEPTH} levels")
    try:
        return json.loads(
            text,
            object_pairs_hook=_object,
            parse_int=_int,
            parse_float=_float,
            parse_constant=_constant,
        )
    except json.JSONDecodeError as exc:
        raise JsonLineError(f"not JSON: {exc.msg}", exc.colno) from None
    except RecursionError:  # bounded above; kept so that no input can reach the interpreter's limit
        raise JsonLineError(f"arrays and objects nest deeper than {MAX_DEPTH} levels") from None


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise JsonLineError(f"the key {shown(key)} appears twice in one object")
        out[key] = value
    return out


def _int(token: str) -> int:
    digits = len(token.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise JsonLineError(f"an integer with {digits} digits (at most {MAX_INT_DIGITS})")
    return int(token)


def _float(token: str) -> float:
    if len(token) > MAX_NUMBER_CHARS:
        raise JsonLineError(f"a number written with {len(token)} characters (at most {MAX_NUMBER_CHARS})")
    value = float(token)
    if not math.isfinite(value):
        raise JsonLineError(f"the number {token} is beyond the range of a double")
    return value


def _constant(token: str) -> Any:
    raise JsonLineError(f'{token} is not JSON; a log writes non-finite values as "nan", "inf", "-inf"')


def shown(text: str, limit: int = 80) -> str:
    """``text`` quoted for an error message: ASCII only, control characters escaped, shortened."""
    quoted = ascii(text[: limit + 1])
    return quoted if len(text) <= limit else quoted[:-1] + "..." + quoted[-1]
