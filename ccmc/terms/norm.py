"""Euclidean bound on a source's error over some DOF (eq. 3), an exact second-order cone."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched
from ccmc.spec.task import NormSpec
from ccmc.terms.base import BoundSlot, Constraint
from ccmc.terms.bound import Bound, BoundFn, checked_bound, parts
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import Block, Source, block

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


class NormConstraint(Constraint):
    """``||J_S dq - target_S||_2 <= eps``, solved as a cone by Clarabel (no polygon)."""

    # assigning it is checked and bumps the task's revision (the fast path lays it out again)
    bound = Watched()

    def __init__(self, name: str, rows: Source, n: int, bound: Bound | BoundFn, unit: str) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.unit = unit
        self.bound = bound

    def _check_bound(self, fn: object) -> Bound | BoundFn:
        out = checked_bound(fn, 1, f"the bound of '{self.name}'")
        if out is None:
            raise InputError(f"norm constraint '{self.name}' needs a bound")
        if isinstance(out, Bound) and (out.constant[0] < 0 or out.factor[0] < 0):
            raise InputError(f"the bound of '{self.name}' must be >= 0, got {out!r}")
        return out

    def bound_slot(self) -> BoundSlot:
        return BoundSlot(1, (self.unit,), relative=self.rows.frame != "joints")

    def apply_bound(self, bound: Any) -> None:
        self.bound = bound

    def saved_bounds(self) -> Any:
        return self.bound

    def restore_bounds(self, saved: Any) -> None:
        self.bound = saved

    def block(self, limits: tuple[Array, Array]) -> Block:
        constant, factor, of, fn = parts(self.bound, 1)
        return block("cone", self.rows, np.eye(self.rows.size), [self.name], [self.unit], constant, b=factor,
                     of=of, dynamic=fn)  # fmt: skip

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        return f"needs |error| {value:.4g} {self.unit}, bound {beta:.4g} {self.unit}"


@builds(NormSpec)
def build_norm(res: Resolver, spec: NormSpec, path: PathKey) -> Build | None:
    """``{kind: norm, frame, dofs, bound, target}``: an exact second-order cone (eq. 3)."""
    found = res.frame_rows(spec, path, one_unit="norm")
    if found is None:
        return None
    rows, _, units = found
    bound = res.bound(spec.bound, units[:1], (*path, "bound"), relative=spec.frame != "joints")
    if bound is None:
        return None
    if bound.constant[0] < 0 or bound.factor[0] < 0:
        res.error((*path, "bound"), "a norm bound is a radius: it must be >= 0")
        return None
    n = res.robot.n
    return Build(f"norm {spec.frame}", lambda name: NormConstraint(name, rows, n, bound, units[0]))
