"""Per-DOF interval bounds on a frame's error (eq. 8, 10; the appendix's RC_INTERVAL_CST)."""

from __future__ import annotations

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched
from ccmc.terms.base import RowsConstraint
from ccmc.terms.frame import BoundFn, FrameRows, checked_bound
from ccmc.terms.state import StepState


class IntervalConstraint(RowsConstraint):
    """``lower_i <= (J_f dq - target)_i <= upper_i`` for each selected DOF i.

    Rows: ``J_S dq <= target + upper`` and ``-J_S dq <= -(target + lower)``; a side given as
    None is not built.
    """

    # assigning these is checked and bumps the task's revision (the fast path lays them out again)
    lower = Watched()
    upper = Watched()

    def _check_lower(self, fn: object) -> BoundFn | None:
        return self._check_side(fn, "lower")

    def _check_upper(self, fn: object) -> BoundFn | None:
        return self._check_side(fn, "upper")

    def _check_side(self, fn: object, side: str) -> BoundFn | None:
        if fn is None and side in self.__dict__.get("_sides", ()):
            raise InputError(f"interval '{self.name}' has a {side} side; it cannot be removed at run time")
        if fn is not None and "_sides" in self.__dict__ and side not in self._sides:
            raise InputError(f"interval '{self.name}' has no {side} side to bound; compile the task with one")
        return checked_bound(fn, len(self.rows.dofs), f"the {side} bound of '{self.name}'")

    def __init__(
        self,
        name: str,
        rows: FrameRows,
        dof_names: list[str],
        units: list[str],
        n: int,
        lower: BoundFn | None,
        upper: BoundFn | None,
    ) -> None:
        k = len(rows.dofs)
        self.rows = rows
        self.name = name
        self.lower, self.upper = lower, upper
        sides = [s for s, fn in (("upper", upper), ("lower", lower)) if fn is not None]
        self._sides = tuple(sides)
        super().__init__(name, n, k * len(sides))
        self.row_names = [f"{name} {d} {s}" for s in sides for d in dof_names]
        self.units = [u for _ in sides for u in units]
        self._e = np.zeros(k)
        self.frame = rows.frame
        self.dofs = rows.dofs
        signs = {"upper": np.eye(k), "lower": -np.eye(k)}
        self.row_map = np.concatenate([signs[s] for s in sides])

    def update(self, state: StepState) -> None:
        J = self.rows.jacobian(state)
        t = self.rows.target(state)
        G, h = [], []
        if self.upper is not None:
            G.append(J)
            h.append(t + self.upper(state))
        if self.lower is not None:
            G.append(-J)
            h.append(-(t + self.lower(state)))
        self._target = t
        self.set_rows(np.concatenate(G), np.concatenate(h))

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        k = len(self.rows.dofs)
        i = index % k
        e = float(self.G_value[index] @ dq) * (1 if self.row_names[index].endswith("upper") else -1) - self._target[i]
        side = self.row_names[index].rsplit(" ", 1)[1]
        bound = self.h_value[index] - self._target[i] if side == "upper" else -self.h_value[index] - self._target[i]
        u = self.units[index]
        return f"needs error {e:.4g} {u}, {side} bound {bound:.4g} {u}"
