"""Poses and body Jacobians of several frames at once, for the controller's fast path.

:meth:`Chain.frame_jacobian` costs a fixed handful of numpy calls per frame. A task reads
the same few frames every step, so :class:`FrameStack` gathers them once at build time
into index tables over the chain's buffers; a step is then one FK pass and about ten numpy
calls for all frames together, written into caller-owned arrays (no allocation per step):

* poses: one gather of each frame's prefix transform, one batched product with the
  frames' fixed offsets;
* Jacobians: one gather of the joint axes and origins (repeated per frame), one
  subtraction of each frame's origin, one batched 3x3 product into each frame's axes,
  then the same cross-product gather ``J = Z00 * Z10 - Z01 * Z11`` as the chain's.

Same numbers as :meth:`Chain.frame_pose` / :meth:`Chain.frame_jacobian` (tested to the
last few ulps), which stay the reference.
"""

from __future__ import annotations

import numpy as np

from ccmc.kinematics.chain import Chain
from ccmc.kinematics.transforms import Array

_EYE4 = np.eye(4)


class FrameStack:
    """Poses ``(F, 4, 4)`` and body Jacobians ``(F, 6, n)`` of ``frames`` after :meth:`update`.

    ``poses`` and ``jacobians`` may be given (C-contiguous arrays of those shapes, e.g.
    views into a larger buffer); they are overwritten by every :meth:`update`.
    """

    def __init__(
        self, chain: Chain, frames: tuple[str, ...], poses: Array | None = None, jacobians: Array | None = None
    ) -> None:
        n = chain.n
        F = len(frames)
        self.chain = chain
        self.frames = frames
        self.poses = np.zeros((F, 4, 4)) if poses is None else poses
        self.jacobians = np.zeros((F, 6, n)) if jacobians is None else jacobians
        if self.poses.shape != (F, 4, 4) or self.jacobians.shape != (F, 6, n):
            raise ValueError(f"FrameStack buffers must have shapes {(F, 4, 4)} and {(F, 6, n)}")
        info = [chain._frames[f] for f in frames]
        src = np.zeros((F, 16), dtype=np.intp)
        offsets = np.zeros((F, 4, 4))
        self._base: list[tuple[int, Array]] = []
        for i, f in enumerate(info):
            if f.source_start < 0:  # a frame on the base: constant pose, zero Jacobian
                self._base.append((i, f.pose.copy()))
                offsets[i] = _EYE4
                continue
            src[i] = f.source_start + np.arange(16)
            offsets[i] = _EYE4 if f.offset is None else f.offset
        self._src_index = src.reshape(-1)
        self._offsets = offsets
        self._all_identity = bool(np.all(offsets == _EYE4))
        self._src = np.zeros((F, 4, 4))
        # X: per frame, the joint axes (n rows) and origins (n rows), base coordinates
        self._x_index = np.concatenate([f.x_index[: 2 * n] for f in info]).reshape(-1) if F else np.zeros(0, np.intp)
        self._X = np.zeros((F, 2 * n, 3))
        self._X_origins = self._X[:, n:, :]
        self._frame_origins = self.poses[:, None, :3, 3]
        self._rows = self.poses[:, :3, :]
        # Y[i] = X[i] @ pose_i[:3]: [R^T a, .] and [R^T (p - p_f), .]; then a 0 and a 1
        size = 8 * n
        self._Ybuf = np.zeros(F * size + 2)
        self._Ybuf[-1] = 1.0
        self._Y = self._Ybuf[: F * size].reshape(F, 2 * n, 4)
        z = np.zeros((2, 2, F, 6, n), dtype=np.intp)
        for i, f in enumerate(info):
            zi = f.z_index
            z[:, :, i] = np.where(zi < size, zi + i * size, np.where(zi == size, F * size, F * size + 1))
        self._z_index = z
        self._Z = np.zeros((2, 2, F, 6, n))
        self._W = np.zeros((2, F, 6, n))

    def update(self, q: Array) -> None:
        """FK at ``q`` (checked, length n), then every frame's pose and body Jacobian."""
        self.chain.update(q)
        self.place()

    def place(self) -> None:
        """Poses and Jacobians from the chain's last :meth:`Chain.update` (for a second FK)."""
        flat = self.chain._flat
        if self._all_identity:
            flat.take(self._src_index, out=self.poses.reshape(-1))
        else:
            flat.take(self._src_index, out=self._src.reshape(-1))
            np.matmul(self._src, self._offsets, out=self.poses)
        for i, pose in self._base:
            self.poses[i] = pose
        flat.take(self._x_index, out=self._X.reshape(-1))
        np.subtract(self._X_origins, self._frame_origins, out=self._X_origins)
        np.matmul(self._X, self._rows, out=self._Y)
        self._Ybuf.take(self._z_index, out=self._Z)
        np.multiply(self._Z[0], self._Z[1], out=self._W)
        np.subtract(self._W[0], self._W[1], out=self.jacobians)

    def place_poses(self, out: Array) -> None:
        """Only the poses from the chain's last update, into ``out`` (F, 4, 4)."""
        flat = self.chain._flat
        if self._all_identity:
            flat.take(self._src_index, out=out.reshape(-1))
        else:
            flat.take(self._src_index, out=self._src.reshape(-1))
            np.matmul(self._src, self._offsets, out=out)
        for i, pose in self._base:
            out[i] = pose
