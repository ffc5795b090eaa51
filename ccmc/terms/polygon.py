"""n half-planes approximating a 2-D norm bound (eq. 4), for QP-only backends."""

from __future__ import annotations

import numpy as np

from ccmc.errors import InputError
from ccmc.revision import Watched
from ccmc.terms.base import RowsConstraint
from ccmc.terms.frame import BoundFn, FrameRows, checked_bound
from ccmc.terms.state import StepState
from ccmc.values import frozen


class PolygonConstraint(RowsConstraint):
    """``[cos t_k, sin t_k] . (J_S dq - target_S) <= eps'``, ``t_k = 2 pi k / n`` (eq. 4).

    ``fit='outer'`` is eq. (4) as printed (eps' = eps: the polygon circumscribes the circle, so
    errors up to eps / cos(pi/n) pass); ``fit='inner'`` uses eps' = eps cos(pi/n), a polygon
    inside the circle, so the norm bound always holds.
    """

    # assigning it is checked and bumps the task's revision (the fast path lays it out again)
    bound = Watched()

    def _check_bound(self, fn: object) -> BoundFn:
        out = checked_bound(fn, 1, f"the bound of '{self.name}'")
        if out is None:
            raise InputError(f"polygon constraint '{self.name}' needs a bound")
        return out

    def __init__(self, name: str, rows: FrameRows, n: int, bound: BoundFn, sides: int, fit: str, unit: str) -> None:
        theta = 2.0 * np.pi * np.arange(1, sides + 1) / sides
        self.name = name
        self.C = frozen(np.stack((np.cos(theta), np.sin(theta)), axis=1))  # (sides, 2)
        self.factor = 1.0 if fit == "outer" else float(np.cos(np.pi / sides))
        self.rows = rows
        self.bound = bound
        super().__init__(name, n, sides)
        self.row_names = [f"{name} side {k + 1}" for k in range(sides)]
        self.units = [unit] * sides
        self.frame = rows.frame
        self.dofs = rows.dofs
        self.row_map = self.C

    def update(self, state: StepState) -> None:
        J = self.rows.jacobian(state)
        t = self.rows.target(state)
        eps = self.factor * float(self.bound(state)[0])
        self.set_rows(self.C @ J, eps + self.C @ t)
