"""n half-planes approximating a 2-D norm bound (eq. 4), for QP-only backends."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched
from ccmc.spec.task import PolygonSpec
from ccmc.terms.base import BoundSlot, Constraint
from ccmc.terms.bound import Bound, BoundFn, checked_bound, parts
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import Block, Source, block

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


def polygon(sides: int) -> Array:
    """The (sides, 2) outward directions ``[cos t_k, sin t_k]``, ``t_k = 2 pi k / sides``."""
    theta = 2.0 * np.pi * np.arange(1, sides + 1) / sides
    return np.stack((np.cos(theta), np.sin(theta)), axis=1)


class PolygonConstraint(Constraint):
    """``[cos t_k, sin t_k] . (J_S dq - target_S) <= eps'``, ``t_k = 2 pi k / n`` (eq. 4).

    ``fit='outer'`` is eq. (4) as printed (eps' = eps: the polygon circumscribes the circle, so
    errors up to eps / cos(pi/n) pass); ``fit='inner'`` uses eps' = eps cos(pi/n), a polygon
    inside the circle, so the norm bound always holds.
    """

    # assigning it is checked and bumps the task's revision (the fast path lays it out again)
    bound = Watched()

    def __init__(
        self, name: str, rows: Source, n: int, bound: Bound | BoundFn, sides: int, fit: str, unit: str
    ) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.sides = sides
        self.factor = 1.0 if fit == "outer" else float(np.cos(np.pi / sides))
        self.row_names = [f"{name} side {k + 1}" for k in range(sides)]
        self.units = [unit] * sides
        self.bound = bound

    def _check_bound(self, fn: object) -> Bound | BoundFn:
        out = checked_bound(fn, 1, f"the bound of '{self.name}'")
        if out is None:
            raise InputError(f"polygon constraint '{self.name}' needs a bound")
        return out

    def bound_slot(self) -> BoundSlot:
        return BoundSlot(1, (self.units[0],), relative=self.rows.frame != "joints")

    def apply_bound(self, bound: Any) -> None:
        self.bound = bound

    def saved_bounds(self) -> Any:
        return self.bound

    def restore_bounds(self, saved: Any) -> None:
        self.bound = saved

    def block(self, limits: tuple[Array, Array]) -> Block:
        constant, factor, of, fn = parts(self.bound, 1)
        s, f = self.sides, self.factor
        dynamic = None if fn is None else (lambda step: np.full(s, f * float(np.asarray(fn(step)).reshape(-1)[0])))
        return block("inequality", self.rows, polygon(s), self.row_names, self.units, np.full(s, f * constant[0]),
                     b=np.full(s, f * factor[0]), of=of * s, dynamic=dynamic)  # fmt: skip


@builds(PolygonSpec)
def build_polygon(res: Resolver, spec: PolygonSpec, path: PathKey) -> Build | None:
    """``{kind: polygon, frame, dofs (2), bound, sides, fit, target}`` (eq. 4)."""
    found = res.frame_rows(spec, path, one_unit="polygon")
    if found is None:
        return None
    rows, _, units = found
    if rows.size != 2:
        res.error((*path, "dofs"), f"a polygon (eq. 4) approximates a 2-D norm: give exactly 2 DOF, got {rows.size}")
        return None
    bound = res.bound(spec.bound, units[:1], (*path, "bound"), relative=spec.frame != "joints")
    if bound is None:
        return None
    n, sides, fit = res.robot.n, spec.sides, spec.fit
    unit = units[0]
    return Build(f"polygon {spec.frame}", lambda name: PolygonConstraint(name, rows, n, bound, sides, fit, unit))
