"""Scene frames and region placements: rigid poses a user may change between steps.

A pose is set whole (one reference swap), so a step that reads it sees the old pose or the new
one, never half of each; it is checked when set: a 4x4 homogeneous transform of real numbers,
finite, its rotation orthonormal (to 1e-6, then made exact), its position within
``ccmc.limits.MAX_VALUE``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_VALUE
from ccmc.values import frozen, real_matrix

ORTHONORMAL_TOL = 1e-6
"""How far a given rotation may be from orthonormal (max |R'R - I|) before it is refused."""


def rigid_pose(value: Any, what: str) -> Array:
    """``value`` as a read-only 4x4 rigid transform (see the module doc), or InputError."""
    T = real_matrix(value, 4, 4, what, detail=" (a 4x4 homogeneous transform, mm)", limit=MAX_VALUE)
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"{what}: the last row of a 4x4 transform is [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if not off <= ORTHONORMAL_TOL or np.linalg.det(R) <= 0.0:
        det = float(np.linalg.det(R))
        raise InputError(f"{what}: the rotation part is not a rotation (|R'R - I| = {off:.3g}, det {det:.3g})")
    u, _, vt = np.linalg.svd(R)
    out = np.eye(4)
    out[:3, :3] = u @ vt
    out[:3, 3] = T[:3, 3]
    return frozen(out)


class Placement:
    """Where a region is: its own pose (``pose``, in its scene frame or the base) and the scene
    frame it moves with (or None). :meth:`base` is the pose in base coordinates now."""

    def __init__(self, scene: SceneFrame | None, pose: Array | None = None) -> None:
        self.scene = scene
        self.pose: Array = frozen(np.eye(4) if pose is None else pose)

    def set_pose(self, pose: Any, what: str) -> None:
        self.pose = rigid_pose(pose, what)

    def base(self) -> Array:
        own = self.pose
        return own if self.scene is None else self.scene.pose @ own


class SceneFrame:
    """A named frame of the scene (the patient, a registered organ) in base coordinates."""

    def __init__(self, name: str, pose: Array) -> None:
        self.name = name
        self.pose: Array = rigid_pose(pose, f"scene frame '{name}'")

    def set_pose(self, pose: Any) -> None:
        """The frame's new pose (4x4, base coordinates, mm): used from the next step on."""
        self.pose = rigid_pose(pose, f"the pose of scene frame '{self.name}'")
