"""Kinematics: elementary transforms, chains, FK, body Jacobians and eq. (14)-(15)."""

from ccmc.kinematics.chain import Chain, FrameMount, JointElement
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
    "FrameMount",
    "JointElement",
    "elementary",
    "frame_map",
    "inverse",
    "pose_displacement",
    "rotation_from_vector",
    "rotation_vector",
]
