"""A robot: joints, limits, named frames, FK and body Jacobians (files: :mod:`ccmc.robot_file`)."""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ccmc.envelope.parts import Part
from ccmc.errors import InputError, unknown_name
from ccmc.kinematics.chain import Chain, FrameKinematics
from ccmc.kinematics.transforms import Array
from ccmc.revision import Revision, Sealed
from ccmc.values import frozen, real_vector

RESERVED_FRAMES = ("joints",)


BoolArray = NDArray[np.bool_]


def _frozen_bools(values: Sequence[bool] | BoolArray) -> BoolArray:
    out: BoolArray = frozen(values, dtype=bool)
    return out


class Robot(Sealed):
    """A serial robot: joints, limits, named frames, FK and body Jacobians (mm, rad).

    Build one with :func:`~ccmc.robot_file.load_robot`. ``q`` always has one entry per joint
    in ``joint_names`` order, locked and passive joints included.

    The joint limits may change at run time: assign ``robot.lower`` / ``robot.upper`` or call
    :meth:`set_limits` (validated; every controller of the robot uses them from its next step
    on). Every array a robot hands out is read-only, and its structure (joints, chain, frames,
    locks) is fixed once built. The kinematics methods may be called from several threads.
    """

    FIXED = frozenset(
        {"name", "source", "joint_names", "n", "prismatic", "passive", "lock", "locked", "home", "chain",
         "frames", "n_free", "redundant", "revision", "parts"}
    )  # fmt: skip
    REBUILD = "build a new robot (ccmc.load_robot)"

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
        parts: Mapping[str, Part] | None = None,
    ) -> None:
        self.name = name
        self.source = source
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.n = len(self.joint_names)
        self._q_detail = f" ({', '.join(self.joint_names)})"
        self.revision = Revision()
        """Counts changes of the limits (controllers compare it before each step)."""
        self._lock = threading.RLock()
        self._limits = (frozen(np.zeros(self.n)), frozen(np.zeros(self.n)))
        self.set_limits(lower, upper)
        self.prismatic = _frozen_bools(prismatic)
        self.passive = _frozen_bools(passive)
        self.lock: MappingProxyType[str, float] = MappingProxyType(dict(lock))
        self.locked = _frozen_bools([j in self.lock for j in self.joint_names])
        self.home = frozen(home)
        self.chain = chain
        self.frames: tuple[str, ...] = chain.frame_names
        self.n_free = int(np.sum(~self.locked & ~self.passive))
        self.redundant = bool(self.n_free >= 6) if redundant is None else bool(redundant)
        self.parts: MappingProxyType[str, Part] = MappingProxyType(dict(parts or {}))
        """Named parts of the mechanism (the robot file's ``geometry:``) that envelopes name."""
        self.seal()

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, joints={list(self.joint_names)}, frames={list(self.frames)})"

    # -- joint limits (the state that may change at run time) ---------------------------
    @property
    def lower(self) -> Array:
        """Lower joint limits (n,), mm or rad; read-only (assign a new vector to change them)."""
        return self._limits[0]

    @lower.setter
    def lower(self, value: Any) -> None:
        self.set_limits(lower=value)

    @property
    def upper(self) -> Array:
        """Upper joint limits (n,), mm or rad; read-only (assign a new vector to change them)."""
        return self._limits[1]

    @upper.setter
    def upper(self, value: Any) -> None:
        self.set_limits(upper=value)

    @property
    def limits(self) -> tuple[Array, Array]:
        """(lower, upper) as one consistent pair (both read-only)."""
        return self._limits

    def set_limits(self, lower: Any = None, upper: Any = None) -> None:
        """New joint limits (either or both, n finite numbers each, lower <= upper); a
        controller uses them from its next step. :class:`InputError` says what is wrong."""
        with self._lock:
            names = self.joint_names
            lo, hi = self._limits
            if lower is not None:
                lo = frozen(real_vector(lower, self.n, "lower", names=names, limit=np.inf))
            if upper is not None:
                hi = frozen(real_vector(upper, self.n, "upper", names=names, limit=np.inf))
            crossed = np.flatnonzero(lo > hi)
            if len(crossed):
                text = ", ".join(f"{names[j]} ({lo[j]:g} > {hi[j]:g})" for j in crossed)
                raise InputError(f"lower limits must not be above upper ones; contradictory: {text}")
            self._limits = (lo, hi)
            self.revision.bump()

    # -- input checks -------------------------------------------------------------------
    def check_q(self, q: Any) -> Array:
        """``q`` as a float array of length n (mm, rad); :class:`InputError` otherwise.

        Real numbers only, finite and within ``ccmc.limits.MAX_VALUE``.
        """
        return real_vector(q, self.n, "q", detail=self._q_detail, names=self.joint_names)

    def check_frame(self, frame: str) -> str:
        """``frame`` if the robot has it; :class:`InputError` listing the frames otherwise."""
        if not isinstance(frame, str) or frame not in self.chain.mounts:
            raise InputError(unknown_name("frame", str(frame)[:100], self.frames))
        return frame

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q; :class:`InputError` listing the joints otherwise."""
        if name not in self.joint_names:
            raise InputError(unknown_name("joint", str(name)[:100], self.joint_names))
        return self.joint_names.index(name)

    # -- kinematics ---------------------------------------------------------------------
    def fk(self, q: Any, frame: str) -> Array:
        """4x4 pose of ``frame`` in base coordinates (mm) at joint vector ``q`` (mm, rad)."""
        self.check_frame(frame)
        qv = self.check_q(q)
        with self._lock:
            self.chain.update(qv)
            return self.chain.frame_pose(frame)

    def jacobian(self, q: Any, frame: str) -> Array:
        """Body Jacobian (6, n) of ``frame``: rows [v (mm); w (rad)] in the frame's own axes."""
        return self.fk_jacobian(q, frame).jacobian

    def fk_jacobian(self, q: Any, frame: str) -> FrameKinematics:
        """Pose (4, 4) and body Jacobian (6, n) of ``frame`` from one FK pass: ``T, J = ...``."""
        self.check_frame(frame)
        qv = self.check_q(q)
        with self._lock:
            return self.chain.pose_jacobian(qv, frame)

    def kinematics(self, q: Any, frames: Sequence[str] | None = None) -> dict[str, FrameKinematics]:
        """Poses and body Jacobians of several frames (default: all) from one FK pass."""
        names = self.frames if frames is None else [self.check_frame(f) for f in frames]
        qv = self.check_q(q)
        with self._lock:
            self.chain.update(qv)
            return {f: FrameKinematics(self.chain.frame_pose(f), self.chain.frame_jacobian(f)) for f in names}

    def within_limits(self, q: Any) -> bool:
        """True when every joint of ``q`` is inside [lower, upper] (limits included)."""
        arr = self.check_q(q)
        lo, hi = self._limits
        return bool(np.all(arr >= lo) and np.all(arr <= hi))
