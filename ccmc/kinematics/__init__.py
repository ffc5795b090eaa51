"""Kinematics: elementary transforms, chains, FK, body Jacobians and eq. (14)-(15)."""

from ccmc.kinematics.chain import Chain, FrameKinematics, FrameMount, JointElement
from ccmc.kinematics.transforms import (
    elementary,
    frame_map,
    inverse,
    pose_displacement,
    rotation_from_vector,
    rotation_vector,
)

__all__ = [
    "Chain",
    "FrameKinematics",
    "FrameMount",
    "JointElement",
    "elementary",
    "frame_map",
    "inverse",
    "pose_displacement",
    "rotation_from_vector",
    "rotation_vector",
]
