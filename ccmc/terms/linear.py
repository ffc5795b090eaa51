"""General linear constraints on a source's error: ``H e >= h`` (eq. 5, 7, 17)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.spec.task import LinearSpec
from ccmc.terms.base import Constraint
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import Block, Source, block
from ccmc.values import frozen

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


class LinearConstraint(Constraint):
    """``H (J_S dq - target_S) >= h``: the rows ``-H e <= -h``."""

    def __init__(self, name: str, rows: Source, n: int, H: Array, h: Array) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.H = frozen(H)
        self.h = frozen(h)
        self.row_names = [f"{name} row {i + 1}" for i in range(len(self.h))]
        self.units = [""] * len(self.h)

    def block(self, limits: tuple[Array, Array]) -> Block:
        return block("inequality", self.rows, -self.H, self.row_names, self.units, -self.h)


@builds(LinearSpec)
def build_linear(res: Resolver, spec: LinearSpec, path: PathKey) -> Build | None:
    """``{kind: linear, frame, dofs, H, h, target}``: ``H e[dofs] >= h`` (eq. 5, 7)."""
    found = res.frame_rows(spec, path)
    if found is None:
        return None
    rows = found[0]
    H = np.asarray(spec.H, dtype=float)
    if not H.size:
        res.error((*path, "H"), "H is empty")
        return None
    if H.shape[1] != rows.size:
        res.error((*path, "H"), f"H has {H.shape[1]} columns but {rows.size} DOF are selected")
        return None
    n, h = res.robot.n, np.asarray(spec.h, dtype=float)
    return Build(f"linear {spec.frame}", lambda name: LinearConstraint(name, rows, n, H, h))
