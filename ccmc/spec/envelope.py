"""pydantic models of safety motion envelopes: robot geometry, scene frames and regions.

A task file (or a robot file) names parts of the mechanism (``geometry:``): a point, a segment
or a capsule fixed in a robot frame. A ``keep-in`` or ``keep-out`` constraint keeps one part
inside or outside a region of the patient's space, with a margin (mm). Regions are given in
base coordinates, or in a scene frame (``scene:``) whose pose can change at run time (a
registration, a tracker). See docs/envelopes.md.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from ccmc.limits import MAX_VALUE
from ccmc.spec.base import Spec
from ccmc.spec.term import TermSpec
from ccmc.spec.text import shown

Length = float | str
"""A length: mm, or text with a unit such as '2 mm'."""
Angle = float | str
"""An angle: rad, or text such as '30 deg'."""
Element = dict[str, float | str]
"""One elementary transform: {tx: 10}, {rz: 30 deg}, ..."""

ELEMENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
MAX_POLYTOPE_PLANES = 256
"""Planes of one polytope region (each a row of the step's QP for a keep-in)."""
MAX_POSE_ELEMENTS = 32
"""Elementary transforms in one pose or rotation."""


def _vector3(value: list[float], what: str) -> list[float]:
    if len(value) != 3 or not all(math.isfinite(x) for x in value):
        raise ValueError(f"{what} needs 3 finite numbers [x, y, z] (mm), got {shown(value)}")
    if any(abs(x) > MAX_VALUE for x in value):  # beyond it the geometry's products overflow
        raise ValueError(f"{what}: coordinates are at most {MAX_VALUE:g} mm in magnitude, got {shown(value)}")
    return value


def _direction(value: list[float], what: str) -> list[float]:
    _vector3(value, what)
    if not math.hypot(*value) > 0:
        raise ValueError(f"{what} must not be zero, got {shown(value)}")
    return value


def _elements(value: list[Element], what: str, rotations_only: bool = False) -> list[Element]:
    if len(value) > MAX_POSE_ELEMENTS:
        raise ValueError(f"{what} has {len(value)} elementary transforms; at most {MAX_POSE_ELEMENTS}")
    allowed = ELEMENTS[3:] if rotations_only else ELEMENTS
    for item in value:
        if len(item) != 1 or next(iter(item)) not in allowed:
            keys = ", ".join(map(str, item)) or "none"
            raise ValueError(f"each entry of {what} is one of {', '.join(allowed)} with its value, e.g. "
                             f"{{{allowed[-1]}: 30 deg}}; got keys {shown(keys)}")  # fmt: skip
    return value


class PartSpec(Spec):
    """A part of the mechanism fixed in a robot frame: a point, or a segment (two points), with
    an optional radius (a ball, or a capsule around the segment). Coordinates in the frame (mm)."""

    frame: str = Field(description="the robot frame the part is fixed in (e.g. tool, camera, or a link's frame)")
    point: list[float] | None = Field(None, description="[x, y, z] in the frame (mm)")
    segment: list[list[float]] | None = Field(None, description="[[x, y, z], [x, y, z]]: two points in the frame (mm)")
    radius: Length = Field(0.0, description="ball or capsule radius (mm); 0: the point or segment itself")
    description: str | None = None

    @field_validator("point")
    @classmethod
    def _point(cls, v: list[float] | None) -> list[float] | None:
        return None if v is None else _vector3(v, "point")

    @field_validator("segment")
    @classmethod
    def _segment(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is None:
            return None
        if len(v) != 2:
            raise ValueError(f"segment needs 2 points [[x, y, z], [x, y, z]], got {len(v)}")
        return [_vector3(p, "each point of segment") for p in v]

    @model_validator(mode="after")
    def _one_shape(self) -> PartSpec:
        if (self.point is None) == (self.segment is None):
            raise ValueError("give point: [x, y, z] or segment: [[x, y, z], [x, y, z]] (one of them)")
        return self


class SceneFrameSpec(Spec):
    """A frame of the scene (the patient, a registered organ, a tracked tool) in base
    coordinates; regions given in it move with it (``Controller.set_scene_pose``)."""

    pose: list[Element] = Field(default_factory=list, description="its initial pose: elementary transforms")
    description: str | None = None

    @field_validator("pose")
    @classmethod
    def _pose(cls, v: list[Element]) -> list[Element]:
        return _elements(v, "pose")


class HalfSpaceSpec(Spec):
    """The side of a plane its normal points to: ``{y : normal . (y - point) >= 0}``."""

    point: list[float] = Field(description="a point of the plane [x, y, z] (mm)")
    normal: list[float] = Field(description="the plane's normal, pointing into the region")

    @field_validator("point")
    @classmethod
    def _point(cls, v: list[float]) -> list[float]:
        return _vector3(v, "point")

    @field_validator("normal")
    @classmethod
    def _normal(cls, v: list[float]) -> list[float]:
        return _direction(v, "normal")


class BoxSpec(Spec):
    """A box: its centre, edge lengths and orientation."""

    center: list[float] = Field(description="[x, y, z] (mm)")
    size: list[Length] = Field(description="edge lengths along its own x, y, z (mm)")
    rotation: list[Element] = Field(
        default_factory=list, description="its axes: elementary rotations, e.g. [{rz: 30 deg}]"
    )

    @field_validator("center")
    @classmethod
    def _center(cls, v: list[float]) -> list[float]:
        return _vector3(v, "center")

    @field_validator("size")
    @classmethod
    def _size(cls, v: list[Length]) -> list[Length]:
        if len(v) != 3:
            raise ValueError(f"size needs 3 edge lengths [x, y, z] (mm), got {len(v)}")
        return v

    @field_validator("rotation")
    @classmethod
    def _rotation(cls, v: list[Element]) -> list[Element]:
        return _elements(v, "rotation", rotations_only=True)


class SphereSpec(Spec):
    """A ball: centre and radius."""

    center: list[float] = Field(description="[x, y, z] (mm)")
    radius: Length = Field(description="radius (mm)")

    @field_validator("center")
    @classmethod
    def _center(cls, v: list[float]) -> list[float]:
        return _vector3(v, "center")


class CylinderSpec(Spec):
    """A finite cylinder: the centres of its two end discs and its radius."""

    start: list[float] = Field(description="centre of one end disc [x, y, z] (mm)")
    end: list[float] = Field(description="centre of the other end disc [x, y, z] (mm)")
    radius: Length = Field(description="radius (mm)")

    @field_validator("start", "end")
    @classmethod
    def _ends(cls, v: list[float]) -> list[float]:
        return _vector3(v, "start and end each")


class ConeSpec(Spec):
    """A finite circular cone (an approach cone): apex, axis into its opening, half-angle, length."""

    apex: list[float] = Field(description="[x, y, z] (mm)")
    axis: list[float] = Field(description="direction from the apex into the cone")
    angle: Angle = Field(description="half-angle (rad, or '20 deg'), below 90 deg")
    length: Length = Field(description="height of the cone from the apex along its axis (mm)")

    @field_validator("apex")
    @classmethod
    def _apex(cls, v: list[float]) -> list[float]:
        return _vector3(v, "apex")

    @field_validator("axis")
    @classmethod
    def _axis(cls, v: list[float]) -> list[float]:
        return _direction(v, "axis")


class PolytopeSpec(Spec):
    """A convex polytope: the intersection of half-spaces (each normal points into it)."""

    planes: list[HalfSpaceSpec] = Field(description="half-spaces {point, normal}, normals pointing inwards")

    @field_validator("planes")
    @classmethod
    def _planes(cls, v: list[HalfSpaceSpec]) -> list[HalfSpaceSpec]:
        if not 1 <= len(v) <= MAX_POLYTOPE_PLANES:
            raise ValueError(f"a polytope needs 1 to {MAX_POLYTOPE_PLANES} planes, got {len(v)}")
        return v


class MeshSpec(Spec):
    """A triangle mesh file (STL, OBJ or PLY; ``pip install 'ccmc[mesh]'``): a closed surface
    bounds the region; an open one (an organ's surface) has the region on the side opposite
    its face normals."""

    file: str = Field(description="path relative to the task file's folder")
    units: Literal["mm", "cm", "m"] = Field("mm", description="the file's length unit")


SHAPES = ("half-space", "box", "sphere", "cylinder", "cone", "polytope", "mesh")


class RegionSpec(Spec):
    """A region of space: exactly one of the shapes."""

    half_space: HalfSpaceSpec | None = Field(None, alias="half-space")
    box: BoxSpec | None = None
    sphere: SphereSpec | None = None
    cylinder: CylinderSpec | None = None
    cone: ConeSpec | None = None
    polytope: PolytopeSpec | None = None
    mesh: MeshSpec | None = None

    @model_validator(mode="after")
    def _one(self) -> RegionSpec:
        given = [s for s in SHAPES if getattr(self, s.replace("-", "_")) is not None]
        if len(given) != 1:
            found = f"got {', '.join(given)}" if given else "got none"
            raise ValueError(f"a region is exactly one of {', '.join(SHAPES)}; {found}")
        return self

    @property
    def shape(self) -> str:
        return next(s for s in SHAPES if getattr(self, s.replace("-", "_")) is not None)

    @property
    def params(self) -> Any:
        return getattr(self, self.shape.replace("-", "_"))


class _EnvelopeSpec(TermSpec):
    geometry: str | PartSpec = Field(description="a part named in geometry: (task or robot file), or one inline")
    region: RegionSpec
    scene: str | None = Field(None, description="the scene frame the region is given in (default: base)")
    margin: Length = Field(0.0, description="clearance the part keeps from the region's boundary (mm)")
    allowance: Length | None = Field(
        None,
        description="extra clearance of the linearized rows, so that the actual motion keeps the margin "
        "(default 0.02 mm)",
    )
    step: Length | None = Field(
        None,
        description="keep-in, curved walls: the sliding per step the rows stay exact for (default 2 mm)",
    )
    faces: int = Field(8, ge=1, le=64, description="mesh: the nearest faces that each give a row")
    enabled: bool = Field(True, description="false: the region is ignored until enabled at run time")


class KeepInSpec(_EnvelopeSpec):
    """The part stays inside the region, ``margin`` from its boundary."""

    kind: Literal["keep-in"]


class KeepOutSpec(_EnvelopeSpec):
    """The part stays outside the region, ``margin`` from it (a start inside may only move out)."""

    kind: Literal["keep-out"]
