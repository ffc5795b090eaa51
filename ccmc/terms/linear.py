"""General linear constraints on a frame's error: ``H e >= h`` (eq. 5, 7, 17)."""

from __future__ import annotations

from ccmc.kinematics.transforms import Array
from ccmc.terms.base import RowsConstraint
from ccmc.terms.frame import FrameRows
from ccmc.terms.state import StepState
from ccmc.values import frozen


class LinearConstraint(RowsConstraint):
    """``H (J_S dq - target_S) >= h``, stored as ``-H J_S dq <= -h - H target_S``."""

    def __init__(self, name: str, rows: FrameRows, n: int, H: Array, h: Array) -> None:
        self.rows = rows
        self.H = frozen(H)
        self.h = frozen(h)
        super().__init__(name, n, len(self.h))
        self.row_names = [f"{name} row {i + 1}" for i in range(len(self.h))]
        self.units = [""] * len(self.h)
        self.frame = rows.frame
        self.dofs = rows.dofs
        self.row_map = -self.H

    def update(self, state: StepState) -> None:
        J = self.rows.jacobian(state)
        t = self.rows.target(state)
        self.set_rows(-self.H @ J, -self.h - self.H @ t)
