"""A constraint kind of one's own, outside ccmc: a half-space on a frame's translation error.

``{kind: halfspace, frame: gaze, normal: [0, 0, 1], offset: 0.5 mm}`` keeps the frame's
translation error e (``d^f x - target`` over x, y, z, in the frame's axes) on one side of a
plane: ``n . e <= offset``. It is one spec model, one term class (its block: one row, the unit
normal on the x, y, z rows of the frame) and one builder, registered with
:func:`ccmc.register_kind`; docs/extending.md walks through it, and tests/test_extending.py
steps it on the cvxpy reference and on the fast path.

    import halfspace   # registers the kind
    task = ccmc.load_task("my-task.yaml")   # may now use kind: halfspace
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

import ccmc
from ccmc.resolve import PathKey, Resolver
from ccmc.spec.task import FrameTermSpec
from ccmc.terms import Constraint
from ccmc.terms.registry import Build
from ccmc.terms.rows import Block, FrameRows, block


class HalfspaceSpec(FrameTermSpec):
    """``n . e[x, y, z] <= offset``: a plane the frame's translation error stays behind."""

    kind: Literal["halfspace"]
    normal: list[float] = Field(description="the plane's outward normal, in the frame's axes")
    offset: float | str = Field(0.0, description="how far beyond the target the plane is (mm)")

    @field_validator("normal")
    @classmethod
    def _direction(cls, v: list[float]) -> list[float]:
        if len(v) != 3 or not all(math.isfinite(x) for x in v) or math.hypot(*v) < 1e-9:
            raise ValueError(f"normal must be a non-zero direction [x, y, z], got {v}")
        return v


class Halfspace(Constraint):
    """The term: one row ``n . e <= offset`` on the x, y, z rows of a frame."""

    def __init__(self, name: str, rows: FrameRows, normal: np.ndarray, offset: float, n: int) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.normal = normal / np.linalg.norm(normal)
        self.offset = offset

    def block(self, limits: tuple[np.ndarray, np.ndarray]) -> Block:
        return block("inequality", self.rows, self.normal[None, :], [self.name], ["mm"], [self.offset])

    def describe(self, row: int, value: float, beta: float, q: np.ndarray, dq: np.ndarray) -> str:
        return f"needs {value:.4g} mm beyond the target along the normal, plane at {beta:.4g} mm"


def build_halfspace(res: Resolver, spec: HalfspaceSpec, path: PathKey) -> Build | None:
    """Check the entry against the robot (errors located in the task file) and make the term."""
    if not res.frame(spec.frame, (*path, "frame"), cartesian="halfspace"):
        return None
    target = res.target(spec, path, 6)
    offset = res.number(spec.offset, "mm", (*path, "offset"))
    if target is None or offset is None:
        return None
    rows = FrameRows(spec.frame, np.arange(3), target[0], target[1], 6)
    normal, n = np.asarray(spec.normal, dtype=float), res.robot.n
    return Build(f"halfspace {spec.frame}", lambda name: Halfspace(name, rows, normal, offset, n))


ccmc.register_kind(HalfspaceSpec, build_halfspace)
