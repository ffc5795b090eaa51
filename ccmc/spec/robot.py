"""pydantic models of robot files (see README, "Robot files")."""

from __future__ import annotations

from pydantic import Field

from ccmc.spec.base import Spec
from ccmc.spec.envelope import PartSpec

Number = float | str
"""A plain number (mm or rad) or text with a unit, e.g. ``'-31 deg'``, ``'pi/2'``."""

Element = dict[str, Number]
"""One elementary transform: exactly one of tx, ty, tz (mm) or rx, ry, rz (rad) as key;
the value is a constant, a constant's name, or a joint's name."""


class JointSpec(Spec):
    """A joint variable: its type (prismatic mm / revolute rad) follows from its transform."""

    lower: Number = Field(description="lower limit (mm or rad)")
    upper: Number = Field(description="upper limit (mm or rad)")
    passive: bool = Field(False, description="not commanded; its motion follows from constraints")
    home: Number = Field(0.0, description="value at the robot's home position")


class FrameSpec(Spec):
    """A named frame: attached after a joint's transform (or at 'base' / 'end'), times an offset."""

    after: str = Field(description="joint name, 'base' or 'end'")
    offset: list[Element] = Field(default_factory=list, description="fixed elementary transforms")
    description: str | None = None


class RobotSpec(Spec):
    """A robot file: a serial chain of elementary transforms with named joints and frames."""

    name: str | None = Field(None, description="robot name (default: the file name)")
    description: str | None = None
    extend: str | None = Field(None, description="robot file this one is based on (relative path)")
    constants: dict[str, Number] = Field(default_factory=dict, description="named constants")
    joints: dict[str, JointSpec] = Field(default_factory=dict)
    chain: list[Element] = Field(default_factory=list, description="elementary transforms, base to tip")
    frames: dict[str, FrameSpec] = Field(default_factory=dict)
    geometry: dict[str, PartSpec] = Field(
        default_factory=dict,
        description="named parts of the mechanism (points, segments, capsules in a frame) that a task's "
        "keep-in / keep-out constraints name",
    )
    lock: dict[str, Number] = Field(
        default_factory=dict, description="joints held to +-band of motion per step (mm or rad)"
    )
    redundant: bool | None = Field(
        None, description="override: is the robot redundant for 6-DOF tasks (default: >= 6 free axes)"
    )
