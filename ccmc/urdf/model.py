"""The URDF model: links, joints, the tree they form and the chain of joints from a base link to a tip.

A URDF joint's transform is ``T(origin.xyz) R_z(yaw) R_y(pitch) R_x(roll)`` times its
motion about (revolute, continuous) or along (prismatic) its unit ``axis``, in the child
frame. Values here are in ccmc units: origins in mm, angles in rad, prismatic limits in mm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ccmc.errors import SpecError, SpecIssue
from ccmc.kinematics.transforms import Array, elementary
from ccmc.limits import MAX_JOINTS
from ccmc.urdf.names import listing, plain_or_shown, shown, unknown

SUPPORTED = ("fixed", "revolute", "continuous", "prismatic")
"""The joint types ccmc converts."""
URDF_JOINT_TYPES = (*SUPPORTED, "floating", "planar")
"""Every URDF joint type."""
MOVABLE = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True, slots=True)
class UrdfJoint:
    """A URDF joint, in ccmc units: origin translation mm, angles rad, prismatic limits mm."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    """unit vector"""
    lower: float
    upper: float
    mimic: bool
    line: int
    column: int

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE

    def origin(self) -> Array:
        """4x4 transform parent link -> joint frame at q = 0 (mm)."""
        roll, pitch, yaw = self.rpy
        T = np.eye(4)
        T[:3, 3] = self.xyz
        return T @ elementary("rz", yaw) @ elementary("ry", pitch) @ elementary("rx", roll)

    def motion(self, q: float) -> Array:
        """4x4 motion of the joint by ``q`` (mm or rad) about / along its unit axis."""
        out = np.eye(4)
        a = np.asarray(self.axis)
        if self.type == "prismatic":
            out[:3, 3] = a * q
        elif self.movable:
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            out[:3, :3] = np.eye(3) + math.sin(q) * K + (1.0 - math.cos(q)) * (K @ K)
        return out


@dataclass
class UrdfModel:
    """The links and joints of a URDF, with the parent joint of every child link (a tree, checked)."""

    file: str
    name: str
    links: dict[str, tuple[int, int]]
    """link name -> (line, column)"""
    joints: dict[str, UrdfJoint]
    parent_joint: dict[str, UrdfJoint]
    """child link -> the joint that has it as child"""

    def issue(self, joint: UrdfJoint | None, field: str, message: str) -> SpecIssue:
        line, column = (joint.line, joint.column) if joint else (0, 0)
        return SpecIssue(self.file, line, column, field, message)

    def check_link(self, link: str, option: str) -> None:
        """SpecError naming ``option`` (``--tip`` ...) when ``link`` is not a link of the URDF."""
        if link not in self.links:
            raise SpecError([SpecIssue(self.file, 0, 0, option, unknown("link", link, self.links))])

    def root_of(self, link: str) -> str:
        while link in self.parent_joint:
            link = self.parent_joint[link].parent
        return link

    def ancestors(self, link: str) -> list[str]:
        """``link`` and every link above it, up to its root."""
        out = [link]
        while out[-1] in self.parent_joint:
            out.append(self.parent_joint[out[-1]].parent)
        return out

    def path(self, base: str, tip: str, option: str = "--tip") -> list[UrdfJoint]:
        """The joints from ``base`` down to ``tip`` (base first), at most :data:`ccmc.limits.MAX_JOINTS`.

        :class:`SpecError` (naming ``option``) if there is no such chain or it is longer;
        the joints are counted walking up from ``tip`` before anything is built.
        """
        self.check_link(base, "--base")
        self.check_link(tip, option)
        joints: list[UrdfJoint] = []
        link = tip
        while link != base and link in self.parent_joint:
            joint = self.parent_joint[link]
            joints.append(joint)
            link = joint.parent
        if link != base:
            above = self.ancestors(tip)[1:]
            hint = " (did you swap --base and --tip?)" if tip in self.ancestors(base) else ""
            what = "tip link" if option == "--tip" else "link"
            raise SpecError(
                [
                    SpecIssue(
                        self.file,
                        *self.links[tip],
                        option,
                        f"no chain of joints leads from base link {shown(base)} down to {what} {shown(tip)}{hint}; "
                        f"links above {shown(tip)}: {listing(above) if above else 'none (it is a root)'}",
                    )
                ]
            )
        if len(joints) > MAX_JOINTS:
            moving = sum(j.movable for j in joints)
            raise SpecError(
                [
                    SpecIssue(
                        self.file,
                        *self.links[tip],
                        option,
                        f"the chain {plain_or_shown(base)} -> {plain_or_shown(tip)} has {len(joints)} joints "
                        f"({moving} movable); "
                        f"ccmc reads at most {MAX_JOINTS} (ccmc.limits.MAX_JOINTS): choose links nearer each other",
                    )
                ]
            )
        joints.reverse()
        return joints

    def fk(self, joints: Sequence[UrdfJoint], q: Mapping[str, float]) -> Array:
        """Transform from the first joint's parent to the last joint's child (mm) at ``q``."""
        T = np.eye(4)
        for j in joints:
            T = T @ j.origin()
            if j.movable:
                T = T @ j.motion(q[j.name])
        return T
