"""Per-step data every term reads in ``update``: q, the command, frame poses and Jacobians."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ccmc.kinematics.transforms import Array, frame_map, inverse


@dataclass
class StepState:
    """One control step's inputs and kinematics (mm, rad).

    ``poses[f]`` is the 4x4 pose of frame f in base coordinates and ``jacobians[f]`` its body
    Jacobian (6, n); ``jacobians['joints']`` is the identity. ``command`` is dx_d in
    ``command_frame`` coordinates.
    """

    q: Array
    command: Array
    command_frame: str
    poses: dict[str, Array]
    jacobians: dict[str, Array]
    lower: Array
    upper: Array
    _carried: dict[str, Array] = field(default_factory=dict)

    @property
    def command_translation(self) -> float:
        """|dx_d[x, y, z]| (mm)."""
        v = self.command[:3]
        return math.sqrt(v.dot(v))  # = np.linalg.norm(v), without its Python layers

    @property
    def command_rotation(self) -> float:
        """|dx_d[rx, ry, rz]| (rad)."""
        v = self.command[3:]
        return math.sqrt(v.dot(v))

    def carried(self, frame: str) -> Array:
        """The command carried into ``frame`` through the transform between the frames (eq. 14-15).

        The displacement frame ``frame`` makes when it moves rigidly with the command frame
        by dx_d. For zoom-gaze's pure zoom in {c} this is Table I's negation in {g}.
        """
        if frame == self.command_frame:
            return self.command
        cached = self._carried.get(frame)
        if cached is None:
            T_c_f = inverse(self.poses[self.command_frame]) @ self.poses[frame]
            cached = frame_map(T_c_f) @ self.command
            self._carried[frame] = cached
        return cached
