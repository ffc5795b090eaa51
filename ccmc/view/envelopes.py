"""A task's safety envelopes as the viewer draws them: regions, robot parts, clearances.

A ``keep-in`` / ``keep-out`` constraint (:mod:`ccmc.terms.envelope`) keeps a *part* of the
robot (a point, a segment, a capsule in one robot frame) inside or outside a *region* (a
half-space, box, sphere, cylinder, cone, polytope or triangle mesh, in the base or in a scene
frame). :func:`task_envelopes` turns each into a drawable :class:`~ccmc.view.regions.Region`
(in base coordinates: the scene frame's pose times the region's own, as the controller places
it), a :class:`DrawnPart` drawn at its frame's pose each state, and a :class:`DrawnEnvelope`
that ties them together with the part's clearance per state, as the controller measures it
(:meth:`ccmc.Controller.clearances`: the exact distance the check after each step holds to the
margin). Regions are placed where the controller has them: a scene pose set on a controller
during a run is not in a run's files (give that controller to :func:`ccmc.view.write_html` to
draw its poses); a step log records them per step, and :func:`envelopes_per_state` draws each
state's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_REGION_FACES, MAX_VALUE, MAX_VIEW_REGIONS
from ccmc.values import frozen
from ccmc.view.regions import Keep, Region

if TYPE_CHECKING:
    from ccmc.compiler import CompiledTask
    from ccmc.controller import Controller
    from ccmc.terms.envelope import EnvelopeConstraint

AT_MARGIN = 0.05
"""A part within this much (mm) of its envelope's margin is drawn as at it: the rows hold a part
that slides along a region at the margin plus their allowance (0.02 mm by default)."""


@dataclass(frozen=True)
class DrawnPart:
    """A part of the robot an envelope keeps in or out: ``points`` (1 or 2, in robot frame
    ``frame``, mm) and ``radius`` (mm; a ball or a capsule, 0: the point or segment itself)."""

    name: str
    frame: str
    points: Array
    radius: float = 0.0

    def __post_init__(self) -> None:
        label = f"part {str(self.name)[:80]!r}"
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"{label}: name must be a non-empty string")
        if not isinstance(self.frame, str):
            raise InputError(f"{label}: frame must be a frame's name")
        try:
            pts = np.array(self.points, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise InputError(f"{label}: points must be 1 or 2 points [x, y, z] (mm)") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) not in (1, 2):
            raise InputError(f"{label}: points must be 1 or 2 points [x, y, z] (mm), got shape {pts.shape}")
        radius = float(self.radius) if isinstance(self.radius, int | float | np.floating) else math.nan
        if not np.all(np.isfinite(pts)) or np.any(np.abs(pts) > MAX_VALUE) or not 0 <= radius <= MAX_VALUE:
            raise InputError(f"{label}: points and radius must be finite numbers within {MAX_VALUE:g} (radius >= 0)")
        object.__setattr__(self, "points", frozen(pts))
        object.__setattr__(self, "radius", radius)

    @property
    def shape(self) -> str:
        """``point``, ``ball``, ``segment`` or ``capsule``."""
        if len(self.points) == 1:
            return "ball" if self.radius > 0 else "point"
        return "capsule" if self.radius > 0 else "segment"


@dataclass(frozen=True)
class DrawnEnvelope:
    """Envelope ``name``: part ``part`` (an index into the scene's parts) kept in or out of
    region ``region`` (an index into its regions) with ``margin`` mm; ``clearance`` is the part's
    clearance per drawn state (mm; below the margin: closer than it; inf: the envelope is
    disabled), or empty when not known."""

    name: str
    keep: Keep
    part: int
    region: int
    margin: float
    clearance: Array = field(default_factory=lambda: frozen(np.zeros(0)))


class Envelopes(NamedTuple):
    """What :func:`task_envelopes` found: the drawable regions, parts and envelopes, and notes
    on what it could not draw as it is."""

    regions: list[Region]
    parts: list[DrawnPart]
    envelopes: list[DrawnEnvelope]
    notes: list[str]


def envelope_constraints(compiled: CompiledTask) -> list[EnvelopeConstraint]:
    """The compiled task's keep-in and keep-out constraints, in task order."""
    from ccmc.terms.envelope import EnvelopeConstraint

    return [c for c in compiled.constraints if isinstance(c, EnvelopeConstraint)]


def _pose(R: Array, p: Any) -> Array:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _z_along(u: Any) -> Array:
    """A rotation whose z-axis is the unit vector ``u``."""
    z = np.asarray(u, dtype=float) / np.linalg.norm(u)
    other = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = other - z * other.dot(z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def region_shape(region: Any, name: str, budget: int) -> tuple[dict[str, Any], Array, str | None]:
    """A compiled envelope region (:mod:`ccmc.envelope.regions`, in the coordinates it is given
    in) as the keyword arguments of a view :class:`Region` (kind, size, arrays), the shape's
    own pose in those coordinates, and a note when it is drawn otherwise than it is (a mesh of
    more than ``budget`` faces: its bounding box)."""
    from ccmc.envelope.regions import Box, Cone, Cylinder, HalfSpace, Polytope, Sphere

    I3 = np.eye(3)
    if isinstance(region, HalfSpace):  # {n . (y - p) >= 0}; drawn: z <= 0 of a frame at p, z = -n
        return {"kind": "half-space"}, _pose(_z_along(np.negative(region.n)), region.p), None
    if isinstance(region, Box):
        return {"kind": "box", "size": region.h}, _pose(np.column_stack(region.axes), region.c), None
    if isinstance(region, Polytope):  # n . (y - p) >= 0 for each plane: -n . y <= -n . p
        rows = [[-n[0], -n[1], -n[2], -float(np.dot(n, p))] for p, n in region.planes]
        return {"kind": "polytope", "halfspaces": np.array(rows, dtype=float)}, np.eye(4), None
    if isinstance(region, Sphere):
        return {"kind": "sphere", "size": (region.r,)}, _pose(I3, region.c), None
    if isinstance(region, Cylinder):
        middle = np.asarray(region.s) + np.asarray(region.u) * region.length / 2
        return {"kind": "cylinder", "size": (region.r, region.length / 2)}, _pose(_z_along(region.u), middle), None
    if isinstance(region, Cone):
        return {"kind": "cone", "size": (region.alpha, region.length)}, _pose(_z_along(region.u), region.a), None
    if getattr(region, "shape", None) == "mesh":
        V, F = np.asarray(region.V), np.asarray(region.F)
        if len(F) > budget:
            lo, hi = V.min(axis=0), V.max(axis=0)
            half = np.maximum((hi - lo) / 2, 1e-3)
            note = (f"region '{name}': its mesh has {len(F)} faces, more than the view draws (ccmc.limits."
                    f"MAX_REGION_FACES, {MAX_REGION_FACES} for all regions): drawn as its bounding box")  # fmt: skip
            return {"kind": "box", "size": tuple(half)}, _pose(I3, (lo + hi) / 2), note
        return {"kind": "mesh", "vertices": V, "faces": F, "closed": bool(region.closed)}, np.eye(4), None
    raise InputError(f"region '{name}': its shape {type(region).__name__} cannot be drawn")  # a new kind: add it here


def task_envelopes(controller: Controller, q: Array | None = None) -> Envelopes:
    """The envelopes of a controller's task to draw (see the module doc); with ``q`` (one row
    of joint values per drawn state) each envelope's clearance per state."""
    found = _drawn(controller.compiled)
    if q is None:
        return found
    series = np.array([[c[e.name] for e in found.envelopes] for c in map(controller.clearances, q)])
    envelopes = [replace(e, clearance=frozen(series[:, i])) for i, e in enumerate(found.envelopes)]
    return found._replace(envelopes=envelopes)


def envelopes_per_state(controller: Controller, q: Array, apply: Callable[[int], None]) -> Envelopes:
    """The envelopes of a controller's task as they were at each drawn state (``q``: one row
    of joints per state), when scene poses or envelopes changed during the run.

    Before state ``k`` is measured, ``apply(k)`` sets the controller's scene poses and
    envelopes as they were then (a step log's record of the step). Each region gets its pose,
    margin and on/off per state where they change (fixed where they do not), each envelope its
    clearance per state and its margin at the start.
    """
    apply(0)
    found = _drawn(controller.compiled)
    constraints = {c.name: c for c in envelope_constraints(controller.compiled)}
    drawn = [constraints[r.name] for r in found.regions]
    own = []  # each region's shape pose in its placement (what the placement's pose moves)
    for region, c in zip(found.regions, drawn, strict=True):
        base = c.rows.placement.base()
        own.append(_rigid_inverse(base) @ region.pose)
    states = len(q)
    poses = np.empty((states, len(drawn), 4, 4))
    margins = np.empty((states, len(drawn)))
    enabled = np.empty((states, len(drawn)), dtype=bool)
    series = np.empty((states, len(found.envelopes)))
    for k in range(states):
        if k:
            apply(k)
        for r, c in enumerate(drawn):
            poses[k, r] = c.rows.placement.base() @ own[r]
            margins[k, r], enabled[k, r] = c.margin, c.enabled
        clearance = controller.clearances(q[k])
        series[k] = [clearance[e.name] for e in found.envelopes]
    regions = []
    for r, region in enumerate(found.regions):
        changes: dict[str, Any] = {}
        if np.any(poses[:, r] != poses[0, r]):
            changes["pose"] = poses[:, r]
        if np.any(margins[:, r] != margins[0, r]):
            changes["margins"] = margins[:, r]
        if np.any(enabled[:, r] != enabled[0, r]):
            changes["enabled_states"] = enabled[:, r]
        regions.append(replace(region, **changes) if changes else region)
    envelopes = [replace(e, clearance=frozen(series[:, i])) for i, e in enumerate(found.envelopes)]
    return found._replace(regions=regions, envelopes=envelopes)


def _rigid_inverse(T: Array) -> Array:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _drawn(compiled: CompiledTask) -> Envelopes:
    """The regions, parts and envelopes of a compiled task's keep-in / keep-out constraints."""
    constraints = envelope_constraints(compiled)
    if len(constraints) > MAX_VIEW_REGIONS:
        raise InputError(
            f"the task has {len(constraints)} envelopes; a view draws at most {MAX_VIEW_REGIONS} regions (ccmc.limits)"
        )
    regions: list[Region] = []
    parts: list[DrawnPart] = []
    envelopes: list[DrawnEnvelope] = []
    notes: list[str] = []
    part_index: dict[tuple[Any, ...], int] = {}
    budget = MAX_REGION_FACES
    for c in constraints:
        rows = c.rows
        keep: Keep = "in" if c.keep == "in" else "out"
        kwargs, own, note = region_shape(rows.region, c.name, budget)
        if note:
            notes.append(note)
        budget -= len(kwargs.get("faces", ()))
        placement = rows.placement
        scene = None if placement.scene is None else placement.scene.name
        kind = kwargs.pop("kind")
        try:
            region = Region(c.name, kind, keep, placement.base() @ own, margin=c.margin, scene=scene,
                            enabled=c.enabled, **kwargs)  # fmt: skip
        except InputError as exc:  # an empty polytope: nothing to draw, the run is still shown
            notes.append(f"region '{c.name}' is not drawn: {exc}")
            continue
        p = rows.part
        key = (p.name, p.frame, p.points, p.radius)
        if key not in part_index:
            part_index[key] = len(parts)
            parts.append(DrawnPart(p.name, p.frame, np.array(p.points, dtype=float), p.radius))
        envelopes.append(DrawnEnvelope(c.name, keep, part_index[key], len(regions), c.margin))
        regions.append(region)
    return Envelopes(regions, parts, envelopes, notes)


def task_regions(compiled: CompiledTask) -> list[Region]:
    """The keep-in and keep-out regions of a compiled task's envelopes, to draw (base coordinates)."""
    return _drawn(compiled).regions


def check_envelopes(
    parts: list[DrawnPart], envelopes: list[DrawnEnvelope], regions: list[Region], states: int
) -> tuple[list[DrawnPart], list[DrawnEnvelope]]:
    """``parts`` and ``envelopes`` checked against the scene: indices in range, the same keep as
    the region, a clearance per state (or none)."""
    for p in parts:
        if not isinstance(p, DrawnPart):
            raise InputError(f"parts must be ccmc.view.envelopes.DrawnPart objects, got {type(p).__name__}")
    for e in envelopes:
        if not isinstance(e, DrawnEnvelope):
            raise InputError(f"envelopes must be ccmc.view.envelopes.DrawnEnvelope objects, got {type(e).__name__}")
        if not (0 <= e.part < len(parts) and 0 <= e.region < len(regions)):
            raise InputError(f"envelope '{e.name}': its part or region is not one of the scene's")
        if regions[e.region].keep != e.keep:
            raise InputError(f"envelope '{e.name}' is keep-{e.keep}, its region keep-{regions[e.region].keep}")
        c = np.asarray(e.clearance, dtype=float)
        if c.shape not in ((0,), (states,)) or not np.all(np.isfinite(c) | (c == np.inf)):
            raise InputError(f"envelope '{e.name}': clearance must be {states} values (mm; inf: disabled) or none")
    return list(parts), list(envelopes)
