"""Drawable regions: the keep-in and keep-out shapes of a task, as the viewer draws them.

A :class:`Region` is a shape in its own frame, placed by a pose in base coordinates (mm), fixed
or one pose per drawn state: a half-space, a box, a sphere, a finite cylinder, a cone, a convex
polytope or a triangle mesh, with a margin (mm) and whether the robot must stay inside it
(``keep="in"``) or outside it (``keep="out"``); the margin and whether the region is enabled may
also be given per state (an envelope changed during a run). The safety envelopes of a task
(``keep-in`` / ``keep-out`` constraints) become regions in :mod:`ccmc.view.envelopes`; a
region can also be made in Python and added to a view.

Shapes, in the region's own frame (its pose maps them to base coordinates):

- ``half-space``: ``z <= 0``; the xy-plane is its boundary, +z points out of it.
- ``box``: centred, half extents ``size = (hx, hy, hz)``.
- ``sphere``: centred, ``size = (radius,)``.
- ``cylinder``: axis z, centred, ``size = (radius, half_length)``.
- ``cone``: apex at the origin, opening along +z, ``size = (half_angle_rad, height)``.
- ``polytope``: ``{p : A p <= b}``, ``halfspaces`` rows ``[a_x, a_y, a_z, b]``; one that is
  unbounded is drawn cut to the view's extent.
- ``mesh``: ``vertices`` (V, 3) and ``faces`` (F, 3) vertex indices (triangles); ``closed``
  False for an open surface (the region is on the side opposite its face normals).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_POLYTOPE_HALFSPACES, MAX_REGION_FACES, MAX_VALUE, MAX_VIEW_REGIONS
from ccmc.values import frozen

RegionKind = Literal["half-space", "box", "sphere", "cylinder", "cone", "polytope", "mesh"]
Keep = Literal["in", "out"]
REGION_KINDS: tuple[str, ...] = get_args(RegionKind)
SIZES: dict[str, tuple[str, ...]] = {
    "half-space": (),
    "box": ("hx", "hy", "hz"),
    "sphere": ("radius",),
    "cylinder": ("radius", "half_length"),
    "cone": ("half_angle", "height"),
    "polytope": (),
    "mesh": (),
}
"""The entries of ``Region.size`` per kind (mm; the cone's half angle in rad)."""


def _finite(values: Any, what: str, shape: tuple[int | None, ...]) -> Array:
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{what} must be an array of numbers, got {type(values).__name__}") from None
    if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape, strict=True)):
        want = "x".join("N" if s is None else str(s) for s in shape)
        raise InputError(f"{what} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_VALUE):
        raise InputError(f"{what} must be finite numbers within {MAX_VALUE:g}")
    return arr


@dataclass(frozen=True)
class Region:
    """A keep-in or keep-out shape to draw (mm, rad, base coordinates); see the module docstring.

    ``pose`` is one 4x4 pose, or one per drawn state (``(states, 4, 4)``: the start, then
    after each step) for a region that moves; ``margins`` and ``enabled_states`` likewise give
    the margin and the on/off per state of a region whose envelope changes during the run
    (``margin`` and ``enabled`` are then the start's: set from them). Every value is checked
    when the region is made (:class:`~ccmc.errors.InputError` names the field).
    """

    name: str
    kind: RegionKind
    keep: Keep
    pose: Array
    margin: float = 0.0
    size: tuple[float, ...] = ()
    halfspaces: Array | None = None
    vertices: Array | None = None
    faces: Array | None = None
    closed: bool = True
    """A mesh: False for an open surface (the region lies on the side opposite its normals)."""
    scene: str | None = None
    """The scene frame the region is given in (shown on the page; the pose already holds it)."""
    enabled: bool = True
    """False: the constraint ignores the region until it is enabled at run time."""
    margins: Array | None = None
    """The margin per drawn state (mm), when it changes during the run (None: ``margin`` throughout)."""
    enabled_states: Array | None = None
    """Whether the region is enabled per drawn state, when that changes (None: ``enabled`` throughout)."""

    def __post_init__(self) -> None:
        label = f"region {str(self.name)[:80]!r}"
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"{label}: name must be a non-empty string")
        if self.kind not in REGION_KINDS:
            raise InputError(f"{label}: kind {str(self.kind)[:40]!r} is not one of {', '.join(REGION_KINDS)}")
        if self.keep not in ("in", "out"):
            raise InputError(f"{label}: keep must be 'in' or 'out', got {str(self.keep)[:40]!r}")
        pose = np.array(self.pose, dtype=float) if isinstance(self.pose, np.ndarray | list | tuple) else None
        if pose is None or pose.shape[-2:] != (4, 4) or pose.ndim not in (2, 3):
            raise InputError(f"{label}: pose must be a 4x4 pose or one per state (states, 4, 4)")
        pose = _finite(pose, f"{label}: pose", (None,) * pose.ndim)
        object.__setattr__(self, "pose", frozen(pose))
        if self.margins is not None:
            margins = _finite(self.margins, f"{label}: margins", (None,))
            if not len(margins) or np.any(margins < 0):
                raise InputError(f"{label}: margins must be one margin >= 0 mm per drawn state")
            object.__setattr__(self, "margins", frozen(margins))
            object.__setattr__(self, "margin", float(margins[0]))
        margin = float(_finite(self.margin, f"{label}: margin", ()))
        if margin < 0:
            raise InputError(f"{label}: margin must be >= 0 mm, got {margin:g}")
        object.__setattr__(self, "margin", margin)
        if self.enabled_states is not None:
            states = np.asarray(self.enabled_states)
            if states.ndim != 1 or not len(states) or states.dtype != np.bool_:
                raise InputError(f"{label}: enabled_states must be one true or false per drawn state")
            object.__setattr__(self, "enabled_states", frozen(states, dtype=np.bool_))
            object.__setattr__(self, "enabled", bool(states[0]))
        names = SIZES[self.kind]
        size = _finite(self.size, f"{label}: size", (len(names),))
        if np.any(size <= 0):
            raise InputError(f"{label}: size ({', '.join(names)}) must be > 0, got {tuple(size.tolist())}")
        if self.kind == "cone" and not size[0] < np.pi / 2:
            raise InputError(f"{label}: a cone's half angle must be below pi/2 rad, got {size[0]:g}")
        object.__setattr__(self, "size", tuple(float(s) for s in size))
        for flag in ("closed", "enabled"):
            if not isinstance(getattr(self, flag), bool | np.bool_):
                raise InputError(f"{label}: {flag} must be true or false")
            object.__setattr__(self, flag, bool(getattr(self, flag)))
        if self.scene is not None and (not isinstance(self.scene, str) or not self.scene):
            raise InputError(f"{label}: scene must be a scene frame's name or None")
        self._check_arrays(label)

    def _check_arrays(self, label: str) -> None:
        wanted = {"polytope": ("halfspaces",), "mesh": ("vertices", "faces")}.get(self.kind, ())
        for name in ("halfspaces", "vertices", "faces"):
            if name not in wanted and getattr(self, name) is not None:
                raise InputError(f"{label}: a {self.kind} region has no {name}")
            if name in wanted and getattr(self, name) is None:
                raise InputError(f"{label}: a {self.kind} region needs {name}")
        if self.kind == "polytope":
            h = _finite(self.halfspaces, f"{label}: halfspaces", (None, 4))
            if not 1 <= len(h) <= MAX_POLYTOPE_HALFSPACES:
                raise InputError(f"{label}: a polytope needs 1 to {MAX_POLYTOPE_HALFSPACES} half-spaces, got {len(h)}")
            if np.any(np.linalg.norm(h[:, :3], axis=1) == 0):
                raise InputError(f"{label}: every half-space row [a, b] needs a non-zero a")
            object.__setattr__(self, "halfspaces", frozen(h))
            object.__setattr__(self, "_bounded", polytope_bounded(h, self.name))
        if self.kind == "mesh":
            v = _finite(self.vertices, f"{label}: vertices", (None, 3))
            f = _finite(self.faces, f"{label}: faces", (None, 3))
            if not 1 <= len(f) <= MAX_REGION_FACES or len(v) > 3 * MAX_REGION_FACES:
                raise InputError(
                    f"{label}: a mesh needs 1 to {MAX_REGION_FACES} faces and at most {3 * MAX_REGION_FACES} vertices, "
                    f"got {len(f)} and {len(v)}"
                )
            if np.any(f != np.round(f)) or np.any(f < 0) or np.any(f >= len(v)):
                raise InputError(f"{label}: faces must be indices into vertices (0 to {len(v) - 1})")
            object.__setattr__(self, "vertices", frozen(v))
            object.__setattr__(self, "faces", frozen(f, dtype=np.int64))

    @property
    def moves(self) -> bool:
        """True when the region has a pose per state."""
        return self.pose.ndim == 3

    def pose_at(self, state: int) -> Array:
        """The region's pose at drawn state ``state`` (0: the start)."""
        return self.pose[state] if self.moves else self.pose

    def margin_at(self, state: int) -> float:
        """The region's margin at drawn state ``state`` (mm)."""
        return self.margin if self.margins is None else float(self.margins[state])

    def enabled_at(self, state: int) -> bool:
        """Whether the region is enabled at drawn state ``state``."""
        return self.enabled if self.enabled_states is None else bool(self.enabled_states[state])

    @property
    def bounded(self) -> bool:
        """False for a half-space and an unbounded polytope (drawn cut to the view's extent)."""
        if self.kind == "half-space":
            return False
        return bool(getattr(self, "_bounded", True))

    def corners(self) -> Array | None:
        """The 8 corners (8, 3) of a box around the shape in its own frame (mm); None when unbounded."""
        if not self.bounded:
            return None
        s = self.size
        if self.kind == "box":
            lo, hi = -np.array(s), np.array(s)
        elif self.kind == "sphere":
            lo, hi = -np.full(3, s[0]), np.full(3, s[0])
        elif self.kind == "cylinder":
            lo, hi = -np.array([s[0], s[0], s[1]]), np.array([s[0], s[0], s[1]])
        elif self.kind == "cone":
            r = s[1] * np.tan(s[0])
            lo, hi = np.array([-r, -r, 0.0]), np.array([r, r, s[1]])
        else:
            vertices = self.mesh()[0]
            lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        return np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)], dtype=float)

    def mesh(self, clip: tuple[Array, float] | None = None) -> tuple[Array, Array]:
        """(vertices (V, 3), triangles (F, 3)) in the region's frame: a mesh's own, a polytope's hull.

        An unbounded polytope is cut by the cube ``clip = (centre, half edge)`` (its frame,
        mm); without ``clip`` it is an InputError, and so is a cut that leaves nothing.
        """
        if self.kind == "mesh":
            assert self.vertices is not None and self.faces is not None
            return np.asarray(self.vertices), np.asarray(self.faces)
        if self.kind != "polytope":
            raise InputError(f"region '{self.name}': a {self.kind} is drawn from its size, not a mesh")
        assert self.halfspaces is not None
        cached = getattr(self, "_hull", None)
        if cached is not None:
            return cached
        rows = np.asarray(self.halfspaces)
        if not self.bounded:
            if clip is None:
                raise InputError(f"region '{self.name}': the polytope is unbounded; add half-spaces that close it")
            centre, half = np.asarray(clip[0], dtype=float), float(clip[1])
            cube = np.vstack([np.eye(3), -np.eye(3)])
            rows = np.vstack([rows, np.c_[cube, cube @ centre + half]])
            return polytope_mesh(rows, self.name)
        hull = polytope_mesh(rows, self.name)
        object.__setattr__(self, "_hull", hull)
        return hull


def polytope_bounded(halfspaces: Array, name: str = "polytope") -> bool:
    """Whether ``{p : A p <= b}`` (rows ``[A | b]``) is bounded; InputError when it has no interior."""
    from scipy.optimize import linprog

    A, b = halfspaces[:, :3], halfspaces[:, 3]
    free = [(None, None)] * 3
    # an interior point: the centre of the largest ball inside (its radius capped, so that the
    # program is bounded for an unbounded polytope too)
    norms = np.linalg.norm(A, axis=1)
    lp = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.c_[A, norms], b_ub=b, bounds=[*free, (0, 1.0)])
    if lp.status != 0 or lp.x[3] <= 1e-9:
        raise InputError(f"region '{name}': the polytope is empty (its half-spaces have no common interior)")
    # bounded: no coordinate grows without end
    return all(linprog(-c, A_ub=A, b_ub=b, bounds=free).status != 3 for c in np.vstack([np.eye(3), -np.eye(3)]))


def polytope_mesh(halfspaces: Array, name: str = "polytope") -> tuple[Array, Array]:
    """Vertices and outward triangles of the bounded polytope ``{p : A p <= b}`` (rows ``[A | b]``)."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    if not polytope_bounded(halfspaces, name):
        raise InputError(f"region '{name}': the polytope is unbounded; add half-spaces that close it")
    A, b = halfspaces[:, :3], halfspaces[:, 3]
    free = [(None, None)] * 3
    norms = np.linalg.norm(A, axis=1)
    lp = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.c_[A, norms], b_ub=b, bounds=[*free, (0, None)])
    if lp.status != 0 or lp.x[3] <= 1e-9:
        raise InputError(f"region '{name}': the polytope is empty (its half-spaces have no common interior)")
    try:
        with np.errstate(divide="ignore", invalid="ignore"):
            points = HalfspaceIntersection(np.c_[A, -b], lp.x[:3]).intersections
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        raise InputError(f"region '{name}': the polytope has no volume to draw") from None
    faces = hull.simplices.copy()
    # orient every triangle outward (its normal away from the interior point)
    centre = points[hull.vertices].mean(axis=0)
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normal, tri[:, 0] - centre) < 0
    faces[inward] = faces[inward][:, ::-1]
    return points, faces


def check_regions(regions: Sequence[Region], states: int) -> list[Region]:
    """``regions`` as a list, each a :class:`Region` whose per-state pose (if any) has ``states`` entries."""
    out = list(regions)
    if len(out) > MAX_VIEW_REGIONS:
        raise InputError(f"{len(out)} regions; the viewer draws at most {MAX_VIEW_REGIONS} (ccmc.limits)")
    faces = 0
    for r in out:
        if not isinstance(r, Region):
            raise InputError(f"regions must be ccmc.view.Region objects, got {type(r).__name__}")
        faces += 0 if r.faces is None else len(r.faces)
        if faces > MAX_REGION_FACES:
            raise InputError(f"the regions have more than {MAX_REGION_FACES} mesh faces together (ccmc.limits)")
        for what, values in (("poses", r.pose if r.moves else None), ("margins", r.margins),
                             ("enabled_states", r.enabled_states)):  # fmt: skip
            if values is not None and len(values) != states:
                raise InputError(
                    f"region '{r.name}' has {len(values)} {what}; a region that changes needs one per drawn state "
                    f"({states}: the start and one after each step)"
                )
    return out
