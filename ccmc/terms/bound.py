"""Bounds of constraint rows: constants, or relative to the command's magnitude.

A :class:`Bound` is ``constant + factor * |dx_d[of]|`` per row (Table I's ``0.001 |dx_d|`` is
a relative bound). It is checked when made and fixed after; a term's bound changes by
assigning a new one (``term.upper = constant_bound(...)``). A plain function of the step
(:class:`~ccmc.problem.StepView`) may serve as a bound too: its value is added each step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import UNBOUNDED
from ccmc.revision import Sealed
from ccmc.terms.rows import MAGNITUDES
from ccmc.values import frozen, real_vector

BoundFn = Callable[[Any], Array]
"""A bound as a function of the step (:class:`~ccmc.problem.StepView`): one value per row."""


class Bound(Sealed):
    """A bound vector ``constant + factor * |dx_d[of]|`` (one entry per row). ``-bound``
    negates both.

    Both are checked when the bound is made (real, finite; :class:`~ccmc.errors.InputError`
    otherwise) and fixed after; a constant beyond ``ccmc.limits.UNBOUNDED`` acts as that far.
    """

    FIXED = frozenset({"constant", "factor", "of"})
    REBUILD = "make a new bound"

    def __init__(self, constant: Any, factor: Any = None, of: str = "translation") -> None:
        if of not in MAGNITUDES:
            raise InputError(f"a relative bound scales with one of {', '.join(MAGNITUDES)}, not {of!r}")
        size = int(np.size(constant)) if isinstance(constant, np.ndarray | list | tuple) else 1
        flat = np.ravel(constant) if isinstance(constant, np.ndarray) else constant
        c = real_vector(flat, size, "a bound", limit=np.inf)
        self.constant = frozen(np.clip(c, -UNBOUNDED, UNBOUNDED))
        f = np.zeros(size) if factor is None else real_vector(factor, size, "a relative bound's factor", limit=np.inf)
        self.factor = frozen(np.clip(f, -UNBOUNDED, UNBOUNDED))
        self.of = of
        self.seal()

    def __repr__(self) -> str:
        return f"Bound(constant={self.constant.tolist()}, factor={self.factor.tolist()}, of={self.of!r})"

    def __neg__(self) -> Bound:
        return Bound(-self.constant, -self.factor, self.of)

    def __len__(self) -> int:
        return len(self.constant)


def constant_bound(values: Any) -> Bound:
    """The same ``values`` every step."""
    return Bound(values)


def relative_bound(factor: float, of: str, k: int) -> Bound:
    """``factor * |dx_d[of]|`` for each of ``k`` rows."""
    return Bound(np.zeros(k), np.full(k, float(factor)), of)


class Negated:
    """``-fn``: the lower side of a symmetric bound given as a function."""

    def __init__(self, fn: BoundFn) -> None:
        self.fn = fn

    def __call__(self, step: Any) -> Array:
        return -np.asarray(self.fn(step), dtype=float)


def negated(fn: Bound | BoundFn) -> Bound | BoundFn:
    """The lower side of a symmetric bound ``fn``."""
    return -fn if isinstance(fn, Bound) else Negated(fn)


def checked_bound(fn: object, rows: int, what: str) -> Bound | BoundFn | None:
    """``fn`` if it can bound ``rows`` rows: None (no bound), a :class:`Bound` of that size, or a
    function of the step (checked when it runs: a non-finite value holds the robot)."""
    if fn is None or (isinstance(fn, Bound) and fn.constant.shape == (rows,)):
        return fn
    if isinstance(fn, Bound):
        raise InputError(f"{what} needs a bound of {rows} entries, got {len(fn.constant)}")
    if callable(fn):
        return fn
    raise InputError(f"{what} must be a Bound (ccmc.terms.bound.constant_bound / relative_bound) or a function of "
                     f"the step, got {fn!r:.80}")  # fmt: skip


def parts(fn: Bound | BoundFn | None, rows: int) -> tuple[Array, Array, tuple[str, ...], BoundFn | None]:
    """(constant, factor, of per row, function) of a bound: what a block's beta is made of."""
    if fn is None:
        return np.zeros(rows), np.zeros(rows), ("translation",) * rows, None
    if isinstance(fn, Bound):
        return np.asarray(fn.constant), np.asarray(fn.factor), (fn.of,) * rows, None
    return np.zeros(rows), np.zeros(rows), ("translation",) * rows, fn
