"""Runtime values from callers: real numbers only, finite, of a sane size, in owned read-only arrays.

Every value a caller hands ccmc at run time (a joint vector, a command, weights, limits, a
port, a bound) goes through :func:`real_vector` or :func:`real_number` once, where it comes
in. Only real numbers are accepted: Python ints and floats of any size (an int too large for
a float is refused, not an OverflowError), numpy integer and float arrays of any width. Booleans,
complex numbers (whose imaginary part numpy would drop), strings and bytes (which numpy would
parse), dates and times, and objects that are not numbers are refused with an
:class:`~ccmc.errors.InputError` that names the value and says what is expected.
"""

from __future__ import annotations

import math
import numbers
import reprlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_VALUE, MAX_WEIGHT

_FLOAT = np.dtype(float)
_REAL_SCALARS = frozenset({int, float, np.float64, np.float32, np.float16, np.int64, np.int32, np.int16, np.int8,
                           np.uint64, np.uint32, np.uint16, np.uint8})  # fmt: skip


def frozen(values: Any, dtype: Any = float) -> Any:
    """A float (or ``dtype``) copy of ``values`` that cannot be written in place: a read-only
    view of a read-only copy, so that writes raise and so does ``setflags(write=True)``."""
    owner = np.array(values, dtype=dtype)
    owner.setflags(write=False)
    out = owner.view()
    out.setflags(write=False)
    return out


_REPR = reprlib.Repr()
_REPR.maxlist = _REPR.maxtuple = 8
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlong = 40


def _shown(value: Any) -> str:
    """A short text of ``value`` for a message, bounded in time and length whatever it is."""
    try:
        text = _REPR.repr(value)
    except Exception:  # a __repr__ that raises
        return f"a {type(value).__name__}"
    return text if len(text) <= 100 else text[:97] + "..."


def _as_float_array(value: Any, what: str) -> Array:
    """``value`` as a float64 array of real numbers, whatever its container (not yet shape-checked).

    ``what`` starts the message of the :class:`InputError` for anything else."""
    if isinstance(value, str | bytes | bytearray | memoryview):
        raise InputError(f"{what}, got {_shown(value)} (text is not a number)")
    if isinstance(value, np.ndarray):
        arr = value
    elif isinstance(value, list | tuple) and all(type(x) in _REAL_SCALARS for x in value):
        out = np.empty(len(value))
        for i, x in enumerate(value):
            try:
                out[i] = x
            except OverflowError:
                raise InputError(f"{what}, got {_shown(value)} (entry {i} is too large for a float)") from None
        return out
    else:
        if isinstance(value, list | tuple):
            for i, x in enumerate(value):
                if isinstance(x, bool | np.bool_):
                    raise InputError(f"{what}, got {_shown(value)} (entry {i} is a boolean)")
        try:
            arr = np.asarray(value)
        except Exception:  # a container numpy cannot read (ragged, a failing iterator, ...)
            raise InputError(f"{what}, got {_shown(value)}") from None
    kind = arr.dtype.kind
    if kind == "f":
        return arr.astype(float, copy=False)
    if kind in "iu":
        return arr.astype(float)
    if kind == "O":
        flat = arr.reshape(-1).tolist() if arr.ndim else [arr.item()]
        out = np.empty(len(flat))
        for i, x in enumerate(flat):
            if isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real):
                raise InputError(f"{what}, got {_shown(value)} (entry {i} is a {type(x).__name__})")
            try:
                out[i] = float(x)
            except (OverflowError, ValueError, TypeError):
                raise InputError(f"{what}, got {_shown(value)} (entry {i} is too large for a float)") from None
        return out.reshape(arr.shape)
    names = {"b": "booleans", "c": "complex numbers", "U": "text", "S": "bytes", "M": "dates", "m": "time spans"}
    raise InputError(f"{what}, got {_shown(value)} ({names.get(kind, arr.dtype.name)}, not real numbers)")


def real_vector(
    value: Any,
    n: int,
    what: str,
    *,
    detail: str = "",
    names: Sequence[str] | None = None,
    limit: float = MAX_VALUE,
) -> Array:
    """``value`` as a float array of shape (n,): real, finite, each entry within ``±limit``.

    ``what`` names the value in messages (``q``, ``command``), ``detail`` follows the count
    (`` (d1, d2, ...)``); ``names`` name the entries in a non-finite or too-large message.
    The result may be ``value`` itself when it already is a float64 array of shape (n,):
    callers that keep it make their own copy.
    """
    if type(value) is np.ndarray and value.dtype is _FLOAT and value.shape == (n,):
        arr = value
    else:
        size = _length(value)
        if size is not None and size != n:
            raise InputError(f"{what} must have {n} entries{detail}, got shape ({size},)")
        arr = _as_float_array(value, f"{what} must be {n} numbers{detail}")
        if arr.shape != (n,):
            raise InputError(f"{what} must have {n} entries{detail}, got shape {arr.shape}")
    values = arr.tolist()
    # inf or nan makes the sum inf or nan (so does an overflow, which the range test then names)
    if not math.isfinite(sum(values)) or (values and not (-limit <= min(values) and max(values) <= limit)):

        def label(index: list[int]) -> str:
            return ", ".join(names[i] if names is not None else str(i) for i in index)

        bad = [i for i, x in enumerate(values) if not math.isfinite(x)]
        if bad:
            raise InputError(f"{what} must be finite numbers; not finite: {label(bad)}")
        big = [i for i, x in enumerate(values) if abs(x) > limit]
        raise InputError(f"{what} must be within ±{limit:g} (ccmc.limits); too large: {label(big)}")
    return arr


def real_matrix(value: Any, rows: int, cols: int, what: str, *, detail: str = "", limit: float = MAX_VALUE) -> Array:
    """``value`` as a float array of shape (rows, cols), checked as :func:`real_vector` checks
    (real, finite, within ``±limit``); the shape is checked before anything is converted."""
    expected = f"{what} must be {rows}x{cols} numbers{detail}"
    if isinstance(value, np.ndarray):
        if value.shape != (rows, cols):
            raise InputError(f"{expected}, got shape {value.shape}")
    elif isinstance(value, list | tuple):
        if len(value) != rows or not all(isinstance(r, list | tuple | np.ndarray) and len(r) == cols for r in value):
            raise InputError(f"{expected}: {rows} rows of {cols}, got {_shown(value)}")
    else:
        raise InputError(f"{expected}, got {_shown(value)}")
    if isinstance(value, np.ndarray):
        flat: Any = value.reshape(-1)
    else:
        flat = [x for r in value for x in (r.reshape(-1).tolist() if isinstance(r, np.ndarray) else r)]
    return real_vector(flat, rows * cols, what, detail=detail, limit=limit).reshape(rows, cols)


def real_number(value: Any, what: str, *, low: float = -MAX_VALUE, high: float = MAX_VALUE) -> float:
    """``value`` as a finite float in [low, high]; :class:`InputError` naming ``what`` otherwise."""
    expected = f"{what} must be a number in [{low:g}, {high:g}], got {_shown(value)}"
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise InputError(expected)
    try:
        x = float(value)
    except (OverflowError, ValueError, TypeError):
        raise InputError(expected) from None
    if not (low <= x <= high):  # also refuses nan
        raise InputError(expected)
    return x


def _length(value: Any) -> int | None:
    """The number of entries of a 1-D container without converting it (None if it has no length)."""
    if isinstance(value, np.ndarray):
        return value.shape[0] if value.ndim == 1 else None
    if isinstance(value, list | tuple):
        return len(value)
    return None


def importance(weights: Any, k: int, frame: str) -> Array:
    """Per-DOF importance (k,) of an objective on ``frame`` from one value for all DOF, a list,
    or packed letters (``'HHHLLH'``); letters ``H, M, L`` are 1, 0.5, 0.1, numbers are taken as
    they are. Each must be in [0, ``ccmc.limits.MAX_WEIGHT``]. The one parser of weights: task
    files, ``Controller.set_weights`` and stages use it. :class:`InputError` says what is wrong.
    """
    from ccmc.spec.task import IMPORTANCE

    raw: Any
    if isinstance(weights, str) and weights not in IMPORTANCE:
        if not weights or any(c not in IMPORTANCE for c in weights):
            raise InputError(f"weights {_shown(weights)}: use letters H, M, L (e.g. 'HHHLLH') or numbers")
        raw = list(weights)
    elif isinstance(weights, list | tuple | np.ndarray):
        raw = weights
    else:
        raw = [weights] * k
    if isinstance(raw, list | tuple):
        if len(raw) != k:
            raise InputError(f"{frame} has {k} DOF, got {len(raw)} weights")
        if any(isinstance(v, str) and v not in IMPORTANCE for v in raw):
            raise InputError(f"weights {_shown(weights)}: use letters H, M, L (e.g. 'HHHLLH') or numbers")
        raw = [IMPORTANCE[v] if isinstance(v, str) else v for v in raw]
    try:
        out = real_vector(raw, k, "weights", limit=MAX_WEIGHT)
    except InputError:
        out = np.full(k, -1.0)
    if out.min(initial=0.0) < 0.0:
        raise InputError(f"weights must be finite numbers in [0, {MAX_WEIGHT:g}] (H = 1), got {_shown(weights)}")
    return out
