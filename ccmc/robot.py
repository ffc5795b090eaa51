"""A robot: joints, limits, named frames, FK and body Jacobians (files: :mod:`ccmc.robot_file`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ccmc.errors import InputError, unknown_name
from ccmc.kinematics.chain import Chain, FrameKinematics
from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched

RESERVED_FRAMES = ("joints",)


class Robot:
    """A serial robot: joints, limits, named frames, FK and body Jacobians (mm, rad).

    Build one with :func:`load_robot`. ``q`` always has one entry per joint in
    ``joint_names`` order, locked and passive joints included.
    """

    # assigning these bumps ccmc.revision (the fast path lays them out again)
    lower = Watched()
    upper = Watched()

    def __init__(
        self,
        name: str,
        joint_names: Sequence[str],
        prismatic: Sequence[bool],
        lower: Array,
        upper: Array,
        passive: Sequence[bool],
        lock: dict[str, float],
        chain: Chain,
        home: Array,
        redundant: bool | None = None,
        source: str = "",
    ) -> None:
        self.name = name
        self.source = source
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.n = len(self.joint_names)
        self.prismatic = np.asarray(prismatic, dtype=bool)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.passive = np.asarray(passive, dtype=bool)
        self.lock = dict(lock)
        self.locked = np.array([j in self.lock for j in self.joint_names], dtype=bool)
        self.home = np.asarray(home, dtype=float)
        self.chain = chain
        self.frames: tuple[str, ...] = chain.frame_names
        self.n_free = int(np.sum(~self.locked & ~self.passive))
        self.redundant = bool(self.n_free >= 6) if redundant is None else bool(redundant)
        self._q_shape = (self.n,)
        for arr in (self.lower, self.upper, self.prismatic, self.passive, self.home):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, joints={list(self.joint_names)}, frames={list(self.frames)})"

    # -- input checks -------------------------------------------------------------------
    def check_q(self, q: Any) -> Array:
        """``q`` as a float array of length n (mm, rad); :class:`InputError` otherwise."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"q must be {self.n} numbers ({', '.join(self.joint_names)}), got {q!r}") from None
        if arr.shape != self._q_shape:
            raise InputError(
                f"q must have {self.n} entries ({', '.join(self.joint_names)}), got shape {arr.shape}"
            )
        # hot path: a float sum in Python (no numpy warnings) is finite when every entry is;
        # when it is not (or it overflowed), look closer
        if not math.isfinite(sum(arr.tolist())) and not np.isfinite(arr).all():
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(arr))]
            raise InputError(f"q must be finite numbers; not finite: {', '.join(bad)}")
        return arr

    def check_frame(self, frame: str) -> str:
        """``frame`` if the robot has it; :class:`InputError` listing the frames otherwise."""
        if frame not in self.chain.mounts:
            raise InputError(unknown_name("frame", frame, self.frames))
        return frame

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q; :class:`InputError` listing the joints otherwise."""
        if name not in self.joint_names:
            raise InputError(unknown_name("joint", name, self.joint_names))
        return self.joint_names.index(name)

    # -- kinematics ---------------------------------------------------------------------
    def fk(self, q: Any, frame: str) -> Array:
        """4x4 pose of ``frame`` in base coordinates (mm) at joint vector ``q`` (mm, rad)."""
        self.check_frame(frame)
        self.chain.update(self.check_q(q))
        return self.chain.frame_pose(frame)

    def jacobian(self, q: Any, frame: str) -> Array:
        """Body Jacobian (6, n) of ``frame``: rows [v (mm); w (rad)] in the frame's own axes."""
        return self.fk_jacobian(q, frame).jacobian

    def fk_jacobian(self, q: Any, frame: str) -> FrameKinematics:
        """Pose (4, 4) and body Jacobian (6, n) of ``frame`` from one FK pass: ``T, J = ...``."""
        if frame not in self.chain.mounts:
            self.check_frame(frame)
        return self.chain.pose_jacobian(self.check_q(q), frame)

    def kinematics(self, q: Any, frames: Sequence[str] | None = None) -> dict[str, FrameKinematics]:
        """Poses and body Jacobians of several frames (default: all) from one FK pass."""
        names = self.frames if frames is None else [self.check_frame(f) for f in frames]
        self.chain.update(self.check_q(q))
        return {f: FrameKinematics(self.chain.frame_pose(f), self.chain.frame_jacobian(f)) for f in names}

    def within_limits(self, q: Any) -> bool:
        """True when every joint of ``q`` is inside [lower, upper] (limits included)."""
        arr = self.check_q(q)
        return bool(np.all(arr >= self.lower) and np.all(arr <= self.upper))
