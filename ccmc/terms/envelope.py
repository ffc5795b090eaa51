"""Safety motion envelopes: a part of the mechanism kept inside or outside a region.

Each step, :class:`EnvelopeRows` places the part (a point or a segment of a robot frame, with
a radius) and the region (in the base, or in a scene frame that may move) and writes one row per
plane and point, ``n . (x + J_x dq) >= n . c + radius + margin + allowance``:

* keep-out (a convex region): the plane that separates the region from the part, through the
  region's point nearest to it (for a segment: at the segment's nearest point), at each point of
  the part: the linearized motion stays outside, so does the whole segment;
* keep-in: every inner plane of the region at each point of the part (a polytope's faces; a
  curved wall's tangent plane, moved in by ``step^2 / (2 rho)`` so that sliding ``step`` mm
  along a wall of curvature radius rho stays inside).

A row the part already breaks (a start inside a keep-out, outside a keep-in, or within the
margin) only forbids going deeper: ``n . J_x dq >= 0``. After the solve, the part's actual
pose (FK at q + dq) is checked against the exact region: a step that would bring it closer
than the margin (or deeper than it started) by more than 1e-6 mm is not executed. The
allowance (default :data:`ALLOWANCE`) is what the linearization may lose before that check
refuses a step. A mesh region (:mod:`ccmc.envelope.mesh`) gives a row per nearby face.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.envelope.parts import Part, point_row
from ccmc.envelope.regions import INF, Box, Cone, Cylinder, HalfSpace, Polytope, Region, Sphere, separating_plane
from ccmc.envelope.scene import Placement
from ccmc.errors import InputError, did_you_mean
from ccmc.kinematics.transforms import Array, rotation_from_vector
from ccmc.limits import MAX_VALUE, UNBOUNDED
from ccmc.resolve import PathKey, Resolver
from ccmc.spec.envelope import KeepInSpec, KeepOutSpec, PartSpec, RegionSpec
from ccmc.terms.base import Constraint
from ccmc.terms.registry import Build, builds
from ccmc.terms.rows import Block, StepRows, block
from ccmc.values import real_number

if TYPE_CHECKING:
    from ccmc.problem import StepView

ALLOWANCE = 0.02
"""Default extra clearance of the rows (mm): the linearization error a step may have (a point
300 mm from the joint that turns it by 0.003 rad, 1 mm of motion, strays 1.4e-3 mm from its
tangent) before the check on the actual motion refuses it."""
STEP = 2.0
"""Default sliding per step (mm) for which a keep-in's curved walls stay exact (see the module doc)."""

Vec = tuple[float, float, float]


class _Now:
    """This step's values of a sealed source: each point's clearance now (mm; negative: past
    the margin's boundary), the pose the region had, written without checks."""

    __slots__ = ("clearance", "inside", "placed", "pose")

    def __init__(self, points: int) -> None:
        self.clearance: list[float] = [INF] * points
        self.placed: Array = np.eye(4)
        self.pose: Array = np.eye(4)
        self.inside = ""


class EnvelopeRows(StepRows):
    """The rows of one envelope (see the module doc), written each step."""

    FIXED = frozenset({"frame", "size", "part", "region", "keep", "planes"})

    def __init__(self, part: Part, region: Region, keep: str, placement: Placement, faces: int = 8) -> None:
        self.frame = part.frame
        self.part = part
        self.region = region
        self.keep = keep
        self.placement = placement
        if not region.convex:  # a mesh: a row per nearby face
            self.planes = faces
        else:
            self.planes = 1 if keep == "out" else region.inner_count
        self.size = self.planes * len(part.points)
        self.margin = 0.0
        self.allowance = ALLOWANCE
        self.step = STEP
        self.enabled = True
        self.extra = 0.0
        """This step's added clearance (mm) after an actual motion missed the margin (see
        :meth:`EnvelopeConstraint.tighten`)."""
        self._now = _Now(len(part.points))
        self._row = np.empty(0)
        self.seal()

    def prepare(self) -> None:
        """The region's query structures (a mesh's hierarchy), built now rather than in the first step."""
        self.region.prepare()

    # -- per step --------------------------------------------------------------------------
    def write(self, step: StepView, J: Array, t: Array) -> None:
        now = self._now
        pose, Jb = step.pose(self.frame), step.jacobian(self.frame)
        placed = self.placement.base()
        now.placed, now.pose = placed, pose.copy()
        now.inside = ""
        if not self.enabled:
            J[:] = 0.0
            t[:] = UNBOUNDED
            now.clearance = [INF] * len(self.part.points)
            return
        Rs, ps = placed[:3, :3], placed[:3, 3]
        R = pose[:3, :3]
        local = [_to_local(Rs, ps, x) for x in self.part.in_base(pose)]
        keep_row = self.margin + self.allowance + self.part.radius
        extra = self.extra
        into_frame = R.T @ Rs  # a direction in the region's axes -> in the frame's
        planes = self._planes(local)
        k = 0
        for e, o in enumerate(self.part.points):
            for n, c, rho in planes[e]:
                kappa = 0.0 if rho == INF else _curvature_allowance(self.step, rho - keep_row)
                gap = n[0] * (local[e][0] - c[0]) + n[1] * (local[e][1] - c[1]) + n[2] * (local[e][2] - c[2])
                slack = gap - keep_row - kappa
                point_row(into_frame @ n, o, Jb, J[k])
                np.negative(J[k], out=J[k])
                t[k] = (slack if slack > 0.0 else 0.0) - extra
                k += 1
        J[k:] = 0.0
        t[k:] = UNBOUNDED
        now.clearance = self._clearance(local)
        worst = min(now.clearance)
        if worst < self.margin - 1e-9:
            depth = self.margin - worst
            place = "outside" if self.keep == "in" else "inside"
            now.inside = (f"'{self.part.name}' starts {depth:.4g} mm {place} the margin of its region; "
                          "no motion takes it deeper")  # fmt: skip

    def _planes(self, local: list[Vec]) -> list[list[tuple[Vec, Vec, float]]]:
        """Per point of the part, the (normal into the allowed side, point, curvature radius)
        of each of its rows."""
        region = self.region
        if not region.convex:
            return region.planes_for(local, self.keep, self.planes, self.part.radius)  # type: ignore[attr-defined]
        if self.keep == "out":
            c, n = separating_plane(region, local[0], local[1] if len(local) == 2 else None)
            return [[(n, c, INF)] for _ in local]
        return [region.inner_planes(x) for x in local]

    def _clearance(self, local: list[Vec]) -> list[float]:
        """Per point, the exact clearance of the part from the region's boundary on its allowed
        side (mm; a segment out of a region: the separating plane's, for both)."""
        region, r = self.region, self.part.radius
        if not region.convex:
            return region.clearance(local, self.keep, r)  # type: ignore[attr-defined]
        if self.keep == "in":
            return [-region.signed_distance(x) - r for x in local]
        if len(local) == 1:
            return [region.signed_distance(local[0]) - r]
        c, n = separating_plane(region, local[0], local[1])
        d = min(_gap(n, c, x) for x in local) - r
        return [d, d]

    def actual_error(self, displacement: Array) -> Array:
        """Entry 0: how far the part's actual pose (the frame moved by ``displacement``, 6, in
        its axes at q) is closer than the margin, or deeper than it started (mm; 0: it holds)."""
        out = np.zeros(self.size)
        if not self.enabled:
            return out
        now = self._now
        Rs, ps = now.placed[:3, :3], now.placed[:3, 3]
        R_d = rotation_from_vector(displacement[3:])
        p_d = displacement[:3]
        # the frame's pose after the motion, in the pose at q: points o -> p_d + R_d o
        moved = [tuple((R_d.dot(o) + p_d).tolist()) for o in self.part.points]
        R, p = now.pose[:3, :3], now.pose[:3, 3]
        local = [_to_local(Rs, ps, tuple((R.dot(m) + p).tolist())) for m in moved]
        after = self._clearance(local)
        worst = 0.0
        for before, a in zip(now.clearance, after, strict=True):
            need = min(self.margin, before)
            worst = max(worst, need - a)
        out[0] = worst
        return out

    def started_outside(self) -> str:
        return self._now.inside

    @property
    def clearance(self) -> list[float]:
        """Per point of the part, its exact clearance at the last loaded step (mm; inf when off)."""
        return list(self._now.clearance)


def _to_local(Rs: Array, ps: Array, x: Vec) -> Vec:
    d = (x[0] - ps[0], x[1] - ps[1], x[2] - ps[2])
    v = Rs.T.dot(d)
    return (float(v[0]), float(v[1]), float(v[2]))


def _gap(n: Vec, c: Vec, x: Vec) -> float:
    return n[0] * (x[0] - c[0]) + n[1] * (x[1] - c[1]) + n[2] * (x[2] - c[2])


def _curvature_allowance(step: float, rho: float) -> float:
    """How far inside a wall of curvature radius ``rho`` its tangent plane must move so that the
    plane's points within ``step`` mm of the contact stay inside: ``rho - sqrt(rho^2 - step^2)``
    (when the wall curves tighter than ``step``, more than the wall's depth: such a row only
    forbids going deeper)."""
    if rho <= step:
        return max(rho, 0.0) + step
    return rho - math.sqrt(rho * rho - step * step)


class EnvelopeConstraint(Constraint):
    """Keep ``part`` in (``keep='in'``) or out (``'out'``) of a region, ``margin`` mm from its
    boundary (see the module doc). ``margin``, ``enabled`` and the region's pose may change
    between steps (:meth:`set_margin`, :meth:`set_enabled`, :meth:`set_pose`)."""

    exact = True
    """The actual motion is checked against the region: a step that breaks it does not move."""
    rows: EnvelopeRows

    def __init__(self, name: str, rows: EnvelopeRows, n: int, margin: float, allowance: float, step: float,
                 enabled: bool) -> None:  # fmt: skip
        self.name = name
        self.rows = rows
        self.n = n
        self.unit = "mm"
        rows.margin = _length(margin, f"the margin of '{name}'")
        rows.allowance = _length(allowance, f"the allowance of '{name}'")
        rows.step = _length(step, f"the step of '{name}'")
        rows.enabled = bool(enabled)
        self._last: tuple[float, float] | None = None  # (extra, missed) of the last tightening

    @property
    def keep(self) -> str:
        return self.rows.keep

    @property
    def margin(self) -> float:
        return self.rows.margin

    def set_margin(self, margin: Any) -> None:
        """The clearance (mm, >= 0) the part keeps from the region from the next step on."""
        self.rows.margin = _length(margin, f"the margin of '{self.name}'")

    @property
    def enabled(self) -> bool:
        return self.rows.enabled

    def set_enabled(self, enabled: Any) -> None:
        """Consider the region (True) or ignore it (False) from the next step on."""
        if not isinstance(enabled, bool | np.bool_):
            raise InputError(f"enabled of '{self.name}' is true or false, got {type(enabled).__name__}")
        self.rows.enabled = bool(enabled)

    def set_pose(self, pose: Any) -> None:
        """The region's own pose (4x4, in its scene frame or the base), from the next step on."""
        self.rows.placement.set_pose(pose, f"the pose of region '{self.name}'")

    def block(self, limits: tuple[Array, Array]) -> Block:
        rows = self.rows
        names = []
        for label in rows.part.labels:
            for i in range(rows.planes):
                plane = "" if rows.planes == 1 else f" plane {i + 1}"
                at = f" ({label})" if label else ""
                names.append(f"{self.name}{plane}{at}")
        return block("inequality", rows, np.eye(rows.size), names, ["mm"] * rows.size, np.zeros(rows.size))

    def actual_violation(self, error: Array) -> float:
        return max(0.0, float(error[0]))

    def tighten(self, amount: float) -> None:
        """Tighten the rows for a re-solve: the first time by 1.5 times what the motion missed;
        then by a secant step, from how much the last tightening reduced the miss (the miss
        falls by less than the tightening where the wall curves or the motion turns)."""
        rows = self.rows
        step = 1.5 * amount
        if self._last is not None:
            extra, missed = self._last
            gain = (missed - amount) / (rows.extra - extra) if rows.extra > extra else 0.0
            if gain > 0.05:
                step = max(step, 1.2 * amount / gain)
        self._last = (rows.extra, amount)
        rows.extra += step + 1e-6

    def relax(self) -> None:
        self.rows.extra = 0.0
        self._last = None

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        place = "in" if self.keep == "in" else "out of"
        return (f"needs {self.rows.part.name} {value - beta:.4g} mm further toward the boundary than "
                f"keeping it {place} the region with margin {self.margin:g} mm allows")  # fmt: skip


def _length(value: Any, what: str) -> float:
    return real_number(value, f"{what} (mm)", low=0.0, high=MAX_VALUE)


# -- building from a task file -------------------------------------------------------------


@builds(KeepInSpec)
def build_keep_in(res: Resolver, spec: KeepInSpec, path: PathKey) -> Build | None:
    """``{kind: keep-in, geometry, region, scene, margin, ...}``: the part stays inside."""
    return _build(res, spec, path, "in")


@builds(KeepOutSpec)
def build_keep_out(res: Resolver, spec: KeepOutSpec, path: PathKey) -> Build | None:
    """``{kind: keep-out, geometry, region, scene, margin, ...}``: the part stays outside."""
    return _build(res, spec, path, "out")


def _build(res: Resolver, spec: KeepInSpec | KeepOutSpec, path: PathKey, keep: str) -> Build | None:
    part = _part(res, spec.geometry, (*path, "geometry"))
    region = _region(res, spec.region, (*path, "region"))
    scene = None if spec.scene is None else res.scene_frame(spec.scene, (*path, "scene"))
    margin = _nonnegative(res, spec.margin, (*path, "margin"))
    allowance = ALLOWANCE if spec.allowance is None else _nonnegative(res, spec.allowance, (*path, "allowance"))
    step = STEP if spec.step is None else _nonnegative(res, spec.step, (*path, "step"))
    if part is None or region is None or margin is None or allowance is None or step is None:
        return None
    if spec.scene is not None and scene is None:
        return None
    if keep == "in" and not getattr(region, "closed", True):
        res.error((*path, "region", "mesh", "file"), "a keep-in mesh must be closed (watertight): it bounds the "
                  "region the part stays in; close its holes, or use keep-out of an open surface")  # fmt: skip
        return None
    n, faces, enabled = res.robot.n, spec.faces, spec.enabled
    where = Placement(scene)

    def make(name: str) -> EnvelopeConstraint:
        rows = EnvelopeRows(part, region, keep, where, faces)
        return EnvelopeConstraint(name, rows, n, margin, allowance, step, enabled)

    return Build(f"keep-{keep} {part.name}", make)


def _nonnegative(res: Resolver, value: float | str, path: PathKey) -> float | None:
    x = res.number(value, "mm", path)
    if x is not None and not 0 <= x <= MAX_VALUE:
        res.error(path, f"must be >= 0 mm, got {x:g}" if x < 0 else f"must be a number in [0, {MAX_VALUE:g}] (mm), "
                                                                    f"got {x:g}")  # fmt: skip
        return None
    return x


def _part(res: Resolver, geometry: str | PartSpec, path: PathKey) -> Part | None:
    """The part an entry names (the task's geometry: section, then the robot's) or gives inline."""
    if isinstance(geometry, str):
        task_parts = {} if res.task is None else res.task.geometry
        robot_parts: Mapping[str, Part] = res.robot.parts
        if geometry in task_parts and geometry in robot_parts:
            res.error(path, f"part '{geometry}' is declared by the task and by robot '{res.robot.name}' "
                            "(its geometry: section); rename one of them")  # fmt: skip
            return None
        if geometry in task_parts:
            return _make_part(res, geometry, task_parts[geometry], ("geometry", geometry))
        if geometry in robot_parts:
            return robot_parts[geometry]
        known = [*task_parts, *robot_parts]
        listed = f"; parts: {', '.join(known)}" if known else "; the task and robot have no geometry: section"
        res.error(path, f"no part '{geometry}'{did_you_mean(geometry, known)}{listed}")
        return None
    return _make_part(res, "part", geometry, path)


def _make_part(res: Resolver, name: str, spec: PartSpec, path: PathKey) -> Part | None:
    frame_ok = res.frame(spec.frame, (*path, "frame"), cartesian="keep-in / keep-out")
    radius = _nonnegative(res, spec.radius, (*path, "radius"))
    if not frame_ok or radius is None:
        return None
    raw = [spec.point] if spec.point is not None else list(spec.segment or [])
    points = tuple((float(p[0]), float(p[1]), float(p[2])) for p in raw)
    if len(points) == 2 and points[0] == points[1]:
        res.error((*path, "segment"), "the two points of a segment must differ (or give point:)")
        return None
    return Part(name, spec.frame, points, radius)


def _vec(v: list[float]) -> Vec:
    return (float(v[0]), float(v[1]), float(v[2]))


def _positive(res: Resolver, value: float | str, unit: str, path: PathKey) -> float | None:
    x = res.number(value, unit, path)
    if x is not None and not 0 < x <= MAX_VALUE:
        limit = f"must be > 0 {unit}" if x <= 0 else f"must be a number in (0, {MAX_VALUE:g}] ({unit})"
        res.error(path, f"{limit}, got {x:g}")
        return None
    return x


def _region(res: Resolver, spec: RegionSpec, path: PathKey) -> Region | None:
    """The region of a spec, in the coordinates it is given in."""
    shape = spec.shape
    p = spec.params
    at = (*path, shape)
    if shape == "half-space":
        return HalfSpace(_vec(p.point), _vec(p.normal))
    if shape == "sphere":
        r = _positive(res, p.radius, "mm", (*at, "radius"))
        return None if r is None else Sphere(_vec(p.center), r)
    if shape == "cylinder":
        r = _positive(res, p.radius, "mm", (*at, "radius"))
        if p.start == p.end:
            res.error((*at, "end"), "a cylinder's start and end must differ")
            return None
        return None if r is None else Cylinder(_vec(p.start), _vec(p.end), r)
    if shape == "cone":
        angle = _positive(res, p.angle, "rad", (*at, "angle"))
        length = _positive(res, p.length, "mm", (*at, "length"))
        if angle is not None and not angle < math.pi / 2:
            res.error((*at, "angle"), f"the half-angle must be below 90 deg, got {math.degrees(angle):g} deg")
            return None
        return None if angle is None or length is None else Cone(_vec(p.apex), _vec(p.axis), angle, length)
    if shape == "box":
        sizes = [_positive(res, v, "mm", (*at, "size", i)) for i, v in enumerate(p.size)]
        T = res.pose(p.rotation, (*at, "rotation"))
        if T is None or any(v is None for v in sizes):
            return None
        axes = tuple(_vec(T[:3, k].tolist()) for k in range(3))
        half = (sizes[0] / 2, sizes[1] / 2, sizes[2] / 2)  # type: ignore[operator]
        return Box(_vec(p.center), half, axes)  # type: ignore[arg-type]
    if shape == "polytope":
        return Polytope([(_vec(h.point), _vec(h.normal)) for h in p.planes])
    from ccmc.envelope.mesh import load_mesh_region

    return load_mesh_region(res, p, at)
