"""Lossless floats in JSON: numbers by ``repr``, non-finite values as ``"nan"``, ``"inf"``, ``"-inf"``.

``repr`` of a double is the shortest text that reads back to the same double, so every
value reads back bit for bit.
"""

from __future__ import annotations

import math
import reprlib
from typing import Any

import numpy as np

from ccmc.limits import MAX_LIST_ITEMS
from ccmc.steplog.records import MAX_MESSAGE_CHARS, MAX_REPR_CHARS

_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def encode(values: Any) -> Any:
    """``values`` as (nested) lists of JSON numbers, exact; non-finite as 'nan' / 'inf' / '-inf'.

    Something that is not numbers at all (a wrong input the controller refused) is kept as
    ``{"repr": "..."}``.
    """
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return {"repr": _repr(values)}
    return _encode_list(arr.tolist())


def encode_input(values: Any) -> Any:
    """A step's ``q`` or ``command`` as the controller reads it (``np.asarray(values, float)``):
    a flat list of numbers when it is one (of at most MAX_LIST_ITEMS), else ``{"repr": text}``.

    Either way a refused input replays as the same refusal (``invalid-input``).
    """
    try:
        arr = np.asarray(values, dtype=float)
    except Exception:  # what np.asarray raises for a wrong input (an object's __array__ may raise anything)
        return {"repr": _repr(values)}
    if arr.ndim != 1 or arr.size > MAX_LIST_ITEMS:
        return {"repr": _repr(values)}
    return _encode_list(arr.tolist())


def log_message(message: str) -> str:
    """A step's message as a log keeps it: lone surrogates written out as escapes, shortened."""
    return str(message).encode("utf-8", "backslashreplace").decode("utf-8")[:MAX_MESSAGE_CHARS]


def _repr(values: Any) -> str:
    """A short, safe text for a value that is not numbers (its own ``__repr__`` may fail)."""
    short = reprlib.Repr()
    short.maxstring = short.maxother = MAX_REPR_CHARS // 4
    try:
        text = short.repr(values)
    except Exception:  # a user object whose __repr__ raises: its type is enough
        text = f"<{type(values).__name__}>"
    return text[:MAX_REPR_CHARS]


def _encode_list(x: Any) -> Any:
    if isinstance(x, list):
        return [_encode_list(v) for v in x]
    if math.isfinite(x):
        return x
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def decode(data: Any) -> Any:
    """The inverse of :func:`encode`: a float array (or the logged repr text of a wrong input)."""
    if isinstance(data, dict) and "repr" in data:
        return str(data["repr"])
    return np.array(_decode_list(data), dtype=float)


def _decode_list(x: Any) -> Any:
    if isinstance(x, list):
        return [_decode_list(v) for v in x]
    if isinstance(x, str):
        if x not in _NON_FINITE:
            raise ValueError(f"'{x}' is not a number")
        return _NON_FINITE[x]
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ValueError(f"{x!r} is not a number")
    return float(x)
