"""An independent check of safety envelopes: where a part is, against the region's definition.

Nothing here uses ccmc's region code. A part's clearance from a region is computed from the
region's definition alone: outside (keep-out), the Euclidean distance between the part's
segment (or point) and the region, as a small convex program solved by cvxpy with Clarabel at
tight tolerances; inside (keep-in), the depth of each end of the part from the region's
definition (a convex region contains a segment when it contains its ends, and a capsule when
the region eroded by the radius contains the segment).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np

TIGHT = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "max_iter": 200}


@dataclass(frozen=True)
class Shape:
    """A region as plain numbers, in base coordinates (see :func:`shape_from_spec`)."""

    kind: str
    data: dict[str, Any]


def shape_from_spec(kind: str, p: dict[str, Any], pose: np.ndarray | None = None) -> Shape:
    """The region of a task-file ``region:`` entry (numbers in mm and rad, no units), moved by
    ``pose`` (4x4) when it is given in a scene frame."""
    T = np.eye(4) if pose is None else np.asarray(pose, dtype=float)
    R, t = T[:3, :3], T[:3, 3]

    def point(v: Any) -> np.ndarray:
        return R @ np.asarray(v, dtype=float) + t

    def direction(v: Any) -> np.ndarray:
        d = R @ np.asarray(v, dtype=float)
        return d / np.linalg.norm(d)

    if kind == "half-space":
        return Shape(kind, {"p": point(p["point"]), "n": direction(p["normal"])})
    if kind == "sphere":
        return Shape(kind, {"c": point(p["center"]), "r": float(p["radius"])})
    if kind == "box":
        axes = R @ np.asarray(p.get("axes", np.eye(3)), dtype=float)  # columns: the box's x, y, z
        return Shape(kind, {"c": point(p["center"]), "h": np.asarray(p["size"], dtype=float) / 2, "E": axes})
    if kind == "cylinder":
        s, e = point(p["start"]), point(p["end"])
        return Shape(kind, {"s": s, "u": (e - s) / np.linalg.norm(e - s), "L": float(np.linalg.norm(e - s)),
                            "r": float(p["radius"])})  # fmt: skip
    if kind == "cone":
        return Shape(kind, {"a": point(p["apex"]), "u": direction(p["axis"]), "alpha": float(p["angle"]),
                            "L": float(p["length"])})  # fmt: skip
    if kind == "polytope":
        return Shape(kind, {"planes": [(point(h["point"]), direction(h["normal"])) for h in p["planes"]]})
    raise ValueError(kind)


def _member(shape: Shape, y: cp.Expression) -> list[cp.Constraint]:
    d = shape.data
    if shape.kind == "half-space":
        return [d["n"] @ (y - d["p"]) >= 0]
    if shape.kind == "sphere":
        return [cp.norm(y - d["c"]) <= d["r"]]
    if shape.kind == "box":
        return [cp.abs(d["E"].T @ (y - d["c"])) <= d["h"]]
    if shape.kind == "cylinder":
        z = d["u"] @ (y - d["s"])
        P = np.eye(3) - np.outer(d["u"], d["u"])
        return [z >= 0, z <= d["L"], cp.norm(P @ (y - d["s"])) <= d["r"]]
    if shape.kind == "cone":
        z = d["u"] @ (y - d["a"])
        P = np.eye(3) - np.outer(d["u"], d["u"])
        return [z <= d["L"], cp.norm(P @ (y - d["a"])) <= math.tan(d["alpha"]) * z]
    if shape.kind == "polytope":
        return [n @ (y - p) >= 0 for p, n in d["planes"]]
    raise ValueError(shape.kind)


def distance_outside(shape: Shape, a: np.ndarray, b: np.ndarray | None) -> float:
    """The Euclidean distance from the point ``a`` (or the segment ``a b``) to the region (0 when
    they meet)."""
    prob, start, along = _distance_problem(shape)
    start.value = np.asarray(a, dtype=float)
    along.value = np.zeros(3) if b is None else np.asarray(b, dtype=float) - a
    prob.solve(solver=cp.CLARABEL, **TIGHT)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"oracle: {prob.status}")
    return max(0.0, float(prob.value))


_PROBLEMS: dict[int, tuple[Shape, cp.Problem, cp.Parameter, cp.Parameter]] = {}


def _distance_problem(shape: Shape) -> tuple[cp.Problem, cp.Parameter, cp.Parameter]:
    """min |y - (a + t (b - a))| over y in the region, t in [0, 1]: made once per shape (a and
    b - a are Parameters), as a region of many faces takes longer to build than to solve."""
    known = _PROBLEMS.get(id(shape))
    if known is not None and known[0] is shape:
        return known[1], known[2], known[3]
    y, tv = cp.Variable(3), cp.Variable()
    start, along = cp.Parameter(3), cp.Parameter(3)
    x = start + tv * along
    prob = cp.Problem(cp.Minimize(cp.norm(y - x)), [*_member(shape, y), tv >= 0, tv <= 1])
    if len(_PROBLEMS) > 64:
        _PROBLEMS.clear()
    _PROBLEMS[id(shape)] = (shape, prob, start, along)
    return prob, start, along


def depth_inside(shape: Shape, x: np.ndarray) -> float:
    """How deep the point ``x`` is inside the region (negative: outside by at least that much
    along some face or wall; the exact depth when inside)."""
    d = shape.data
    if shape.kind == "half-space":
        return float(d["n"] @ (x - d["p"]))
    if shape.kind == "sphere":
        return d["r"] - float(np.linalg.norm(x - d["c"]))
    if shape.kind == "box":
        local = d["E"].T @ (x - d["c"])
        return float(np.min(d["h"] - np.abs(local)))
    if shape.kind == "cylinder":
        v = x - d["s"]
        z = float(d["u"] @ v)
        radial = float(np.linalg.norm(v - z * d["u"]))
        return min(d["r"] - radial, z, d["L"] - z)
    if shape.kind == "cone":
        v = x - d["a"]
        z = float(d["u"] @ v)
        radial = float(np.linalg.norm(v - z * d["u"]))
        wall = (z * math.tan(d["alpha"]) - radial) * math.cos(d["alpha"])
        return min(wall, d["L"] - z)
    if shape.kind == "polytope":
        return min(float(n @ (x - p)) for p, n in d["planes"])
    raise ValueError(shape.kind)


def clearance(shape: Shape, keep: str, points: list[np.ndarray], radius: float) -> float:
    """The part's clearance on its allowed side (mm): outside (keep-out) or inside (keep-in) the
    region, less its radius; negative when it is past the boundary."""
    if keep == "out":
        b = points[1] if len(points) == 2 else None
        dist = distance_outside(shape, points[0], b)
        # the solver's distance of a part that touches or enters the region is ~1e-12, not 0:
        # below 1e-9 mm it is inside, and its depth says how deep
        if dist > 1e-9:
            return dist - radius
        return min(-depth_inside(shape, p) for p in points) - radius  # inside: how deep, roughly
    return min(depth_inside(shape, p) for p in points) - radius
