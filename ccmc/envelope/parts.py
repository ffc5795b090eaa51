"""Parts of the mechanism that envelopes keep in or out: points or segments in a robot frame.

A part is one point (a tool tip; with a radius, a ball) or a segment (an instrument shaft, a
link; with a radius, a capsule), fixed in one robot frame. Its points move rigidly with the
frame, so a point ``o`` (frame coordinates) moves at ``R (J_v - [o]x J_w) dq`` in the base,
from the frame's body Jacobian ``[J_v; J_w]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccmc.kinematics.transforms import Array

Vec = tuple[float, float, float]


@dataclass(frozen=True)
class Part:
    """``points`` (1 or 2, frame coordinates, mm) in robot frame ``frame``, and ``radius`` (mm)."""

    name: str
    frame: str
    points: tuple[Vec, ...]
    radius: float = 0.0

    @property
    def segment(self) -> bool:
        return len(self.points) == 2

    @property
    def labels(self) -> tuple[str, ...]:
        """How row names call each point: '' for a single point, 'start' and 'end' of a segment."""
        return ("",) if len(self.points) == 1 else ("start", "end")

    def in_base(self, pose: Array) -> list[Vec]:
        """The points in base coordinates at the frame's ``pose`` (4x4)."""
        R, p = pose[:3, :3], pose[:3, 3]
        out = []
        for o in self.points:
            x = R.dot(o) + p
            out.append((float(x[0]), float(x[1]), float(x[2])))
        return out


def point_row(normal_frame: Array, o: Vec, J: Array, out: Array) -> None:
    """``out = n' (J_v - [o]x J_w)``: the rate of ``n . x`` of the point ``o`` of a frame with
    body Jacobian ``J`` (6, n), for a direction ``normal_frame`` in the frame's axes."""
    m0, m1, m2 = float(normal_frame[0]), float(normal_frame[1]), float(normal_frame[2])
    # n' [o]x w = (m x o) . w, so minus that is (o x m) . w: one 6-vector times J
    w = (m0, m1, m2, o[1] * m2 - o[2] * m1, o[2] * m0 - o[0] * m2, o[0] * m1 - o[1] * m0)
    np.dot(w, J, out=out)
