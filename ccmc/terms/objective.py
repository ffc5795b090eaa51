"""Weighted least-squares objective on one source of rows: ``||W (J_S dq - target)||`` (eq. 16)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.spec.task import ObjectiveSpec
from ccmc.terms.base import Objective
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import Block, Source, block
from ccmc.values import frozen

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


class FrameObjective(Objective):
    """``||diag(w) (J_S dq - target)||^2`` over the rows of a source (a frame's DOF, joint
    space, or rows written each step such as the upright angle).

    ``weights`` are effective weights, importance x dimensional scale (eq. 21); they may
    change between steps (:meth:`~ccmc.terms.base.Objective.set_weights`), without a rebuild.
    """

    def __init__(self, name: str, rows: Source, weights: Array, n: int, scale: Array | None = None) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.weights = weights
        self.scale = frozen(np.ones(rows.size) if scale is None else scale)
        """Dimensional scale per row (eq. 21); ``weights = importance * scale``."""

    def block(self, limits: tuple[Array, Array]) -> Block:
        k = self.rows.size
        return block("objective", self.rows, np.diag(self.weights), [f"{self.name} {i}" for i in range(k)], [""] * k)


@builds(ObjectiveSpec)
def build_objective(res: Resolver, spec: ObjectiveSpec, path: PathKey) -> Build | None:
    """``{frame, weights, target, scale}``: a weighted objective on all DOF of a frame."""
    found = res.frame_rows(spec, path)
    if found is None:
        return None
    rows = found[0]
    w = res.weights(spec.weights, spec.scale, spec.frame, rows.size, path)
    scale = res.scale(spec.frame, spec.scale, rows.size, (*path, "scale"))
    if w is None or scale is None:
        return None
    weights, n = w, res.robot.n
    return Build(spec.frame, lambda name: FrameObjective(name, rows, weights, n, scale))
