"""Per-DOF interval bounds on a source's error (eq. 8, 10; the appendix's RC_INTERVAL_CST)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched
from ccmc.spec.task import IntervalSpec
from ccmc.terms.base import BoundSlot, Constraint
from ccmc.terms.bound import Bound, BoundFn, checked_bound, negated, parts
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import Block, Source, block

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


class IntervalConstraint(Constraint):
    """``lower_i <= (J_S dq - target)_i <= upper_i`` for each row i of the source.

    Rows: ``e <= upper`` then ``-e <= -lower``; a side given as None is not built. The bounds
    may change at run time (assign a new :class:`~ccmc.terms.bound.Bound`); a side cannot be
    added or removed.
    """

    # assigning these is checked and bumps the task's revision (the fast path lays them out again)
    lower = Watched()
    upper = Watched()

    def __init__(
        self,
        name: str,
        rows: Source,
        dof_names: list[str],
        units: list[str],
        n: int,
        lower: Bound | BoundFn | None,
        upper: Bound | BoundFn | None,
    ) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.lower, self.upper = lower, upper
        self._sides = tuple(s for s, fn in (("upper", upper), ("lower", lower)) if fn is not None)
        self.row_names = [f"{name} {d} {s}" for s in self._sides for d in dof_names]
        self.units = [u for _ in self._sides for u in units]

    def _check_lower(self, fn: object) -> Bound | BoundFn | None:
        return self._check_side(fn, "lower")

    def _check_upper(self, fn: object) -> Bound | BoundFn | None:
        return self._check_side(fn, "upper")

    def _check_side(self, fn: object, side: str) -> Bound | BoundFn | None:
        sides = self.__dict__.get("_sides")
        if sides is not None and fn is None and side in sides:
            raise InputError(f"interval '{self.name}' has a {side} side; it cannot be removed at run time")
        if sides is not None and fn is not None and side not in sides:
            raise InputError(f"interval '{self.name}' has no {side} side to bound; compile the task with one")
        return checked_bound(fn, self.rows.size, f"the {side} bound of '{self.name}'")

    def bound_slot(self) -> BoundSlot:
        k = self.rows.size
        return BoundSlot(k, tuple(self.units[:k]), relative=self.rows.frame != "joints")

    def apply_bound(self, bound: Any) -> None:
        """A symmetric bound: ``upper = bound`` and ``lower = -bound`` on the sides the term has."""
        self.upper = bound if "upper" in self._sides else None
        self.lower = negated(bound) if "lower" in self._sides else None

    def saved_bounds(self) -> Any:
        return (self.lower, self.upper)

    def restore_bounds(self, saved: Any) -> None:
        self.lower, self.upper = saved

    def block(self, limits: tuple[Array, Array]) -> Block:
        k = self.rows.size
        C: list[Array] = []
        a: list[Array] = []
        b: list[Array] = []
        of: list[str] = []
        dynamic: list[tuple[float, BoundFn | None]] = []
        for side, sign in (("upper", 1.0), ("lower", -1.0)):
            if side not in self._sides:
                continue
            fn = self.upper if side == "upper" else self.lower
            constant, factor, o, function = parts(fn, k)
            C.append(sign * np.eye(k))
            a.append(sign * constant)
            b.append(sign * factor)
            of += o
            dynamic.append((sign, function))
        functions = [(s, f) for s, f in dynamic if f is not None]

        def bound_fn(step: object) -> Array:  # the bound functions' part of beta, per row
            out = []
            for s, f in dynamic:
                out.append(s * np.asarray(f(step), dtype=float).reshape(k) if f is not None else np.zeros(k))
            return np.concatenate(out)

        return block(
            "inequality", self.rows, np.concatenate(C), self.row_names, self.units, np.concatenate(a),
            b=np.concatenate(b), of=tuple(of), dynamic=bound_fn if functions else None,
        )  # fmt: skip

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        side = self.row_names[row].rsplit(" ", 1)[1]
        e, bound = (value, beta) if side == "upper" else (-value, -beta)
        u = self.units[row]
        return f"needs error {e:.4g} {u}, {side} bound {bound:.4g} {u}"


@builds(IntervalSpec)
def build_interval(res: Resolver, spec: IntervalSpec, path: PathKey) -> Build | None:
    """``{kind: interval, frame, dofs, bound | lower/upper, target}``."""
    found = res.frame_rows(spec, path)
    if found is None:
        return None
    rows, names, units = found
    relative = spec.frame != "joints"
    lo: Bound | BoundFn | None
    up: Bound | BoundFn | None
    if spec.bound is not None:
        hi = res.bound(spec.bound, units, (*path, "bound"), relative=relative)
        if hi is None:
            return None
        lo, up = negated(hi), hi
    else:
        lo = None if spec.lower is None else res.bound(spec.lower, units, (*path, "lower"), relative=relative)
        up = None if spec.upper is None else res.bound(spec.upper, units, (*path, "upper"), relative=relative)
        if (spec.lower is not None and lo is None) or (spec.upper is not None and up is None):
            return None
    n = res.robot.n
    return Build(f"interval {spec.frame}", lambda name: IntervalConstraint(name, rows, names, units, n, lo, up))
