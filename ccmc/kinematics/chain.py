"""A serial chain of elementary transforms: forward kinematics and body Jacobians.

The chain is stored as one segment per joint, ``G_i(q_i) = C_i @ E(axis_i, q_i)`` where
``C_i`` is the product of the constant transforms before the joint. Each ``G_i`` is affine
in (cos q_i, sin q_i) for revolute and in q_i for prismatic joints, so all of them are
built in one vectorized expression; the prefix products are one 4x4 matmul per joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccmc.kinematics.transforms import Array, elementary_basis


@dataclass(frozen=True)
class FrameMount:
    """Where a named frame sits: after segment ``segment`` (-1: the base) times ``offset``."""

    segment: int
    offset: Array


@dataclass(frozen=True)
class JointElement:
    """One joint in chain order: the constant transform before it and its axis."""

    before: Array
    kind: str
    joint: int


class Chain:
    """Forward kinematics and body Jacobians of a serial chain (mm, rad).

    ``elements`` are in chain order; ``joint`` is the index of each element's joint in q.
    ``mounts`` gives each named frame's place in the chain. The per-call work is a fixed
    number of numpy calls plus one 4x4 product per joint; no Python loop over matrix entries.
    """

    def __init__(self, elements: list[JointElement], mounts: dict[str, FrameMount], n_joints: int) -> None:
        self.n = n_joints
        self.n_segments = m = len(elements)
        self.mounts = mounts
        self.frame_names = tuple(mounts)
        joint = np.array([e.joint for e in elements], dtype=np.intp)
        self._joint: np.ndarray | None = None if np.array_equal(joint, np.arange(n_joints)) else joint
        self._joint_cols = joint
        revolute = np.array([e.kind[0] == "r" for e in elements], dtype=float)
        axis_col = np.array(["xyz".index(e.kind[1]) for e in elements], dtype=np.intp)
        if m == 0:
            raise ValueError("a chain needs at least one joint")
        self._phase = np.array([0.0, -np.pi / 2])  # cos(x - pi/2) = sin(x)
        # G_i = C_i E_i(q_i) = B_i @ [1, cos q_i, sin q_i, q_i]: the revolute basis uses the
        # trig columns, the prismatic basis the last one; the unused columns are zero.
        B = np.zeros((m, 16, 4))
        for i, e in enumerate(elements):
            a0, a1, a2 = (e.before @ basis for basis in elementary_basis(e.kind))
            B[i, :, 0] = a0.ravel()
            if revolute[i]:
                B[i, :, 1], B[i, :, 2] = a1.ravel(), a2.ravel()
            else:
                B[i, :, 3] = a1.ravel()
        self._B = B
        # persistent buffers (a Chain is not re-entrant: one call at a time per instance)
        self._coef = np.ones((m, 4, 1))
        self._trig = self._coef[:, 1:3, 0]
        self._lin = self._coef[:, 3, 0]
        self._prefix = np.empty((m, 4, 4))
        self._G = np.empty((m, 4, 4))
        views_p, views_g = list(self._prefix), list(self._G)
        self._pairs = list(zip(views_p[:-1], views_g[1:], views_p[1:], strict=True))
        # flat indices into the (m, 4, 4) prefix stack: each segment's joint axis and its
        # homogeneous origin (base coordinates), each taken in one call
        seg = np.arange(m)[:, None]
        self._axis_idx = seg * 16 + np.arange(3)[None, :] * 4 + axis_col[:, None]
        self._origin_idx = seg * 16 + np.arange(4)[None, :] * 4 + 3
        self._frame_segment = {name: mount.segment for name, mount in mounts.items()}
        self._frame_offset = {name: mount.offset for name, mount in mounts.items()}
        self._frame_identity = {name: bool(np.array_equal(mount.offset, np.eye(4))) for name, mount in mounts.items()}
        # Per frame, one (12, 6) matrix per segment maps vec(a (x) [d, 1]) to the segment's
        # spatial Jacobian column [v; w]: v = a x d (revolute) or a (prismatic), w = a or 0,
        # zero for joints after the frame's mount. a: axis, d: joint origin -> frame origin.
        self._mix: dict[str, np.ndarray] = {}
        for name, mount in mounts.items():
            K = np.zeros((m, 12, 6))
            for i in range(m):
                if i > mount.segment:
                    continue
                for r in range(3):
                    if revolute[i]:
                        K[i, r * 4 + 3, 3 + r] = 1.0  # w = a
                        for c in range(3):  # v_k = sum eps_{k r c} a_r d_c
                            k = 3 - r - c
                            if r != c:
                                K[i, r * 4 + c, k] = 1.0 if (r, c, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
                    else:
                        K[i, r * 4 + 3, r] = 1.0  # v = a
            self._mix[name] = K
        self._e4 = np.array([0.0, 0.0, 0.0, 1.0])
        self._eye = np.eye(4)

    def segment_transforms(self, q: Array) -> Array:
        """(m, 4, 4) prefix transforms: base -> just after each joint segment, at joint vector q.

        Returns an internal buffer that the next call overwrites; copy what you keep.
        """
        x = q if self._joint is None else q[self._joint]
        np.cos(x[:, None] + self._phase, out=self._trig)
        self._lin[:] = x
        G = self._G
        np.matmul(self._B, self._coef, out=G.reshape(-1, 16, 1))
        P = self._prefix
        P[0] = G[0]
        for prev, g, out in self._pairs:
            prev.dot(g, out=out)
        return P

    def frame_pose(self, prefix: Array, frame: str) -> Array:
        """4x4 pose of ``frame`` (base coordinates, mm) from the prefix stack (a new array)."""
        seg = self._frame_segment[frame]
        base = prefix[seg] if seg >= 0 else self._eye
        if self._frame_identity[frame]:
            return base.copy()
        return base.dot(self._frame_offset[frame])

    def frame_jacobian(self, prefix: Array, pose: Array, frame: str) -> Array:
        """Body Jacobian (6, n) of ``frame`` with pose ``pose``: rows [v; w] in the frame's axes.

        Column of a revolute joint with axis a through point p (base coordinates):
        w = a, v = a x (p_f - p); of a prismatic joint: v = a, w = 0; both rotated by R_f^T.
        """
        flat = prefix.reshape(-1)
        a = flat.take(self._axis_idx)  # (m, 3)
        d1 = (pose[:, 3] + self._e4) - flat.take(self._origin_idx)  # (m, 4): [p_f - p, 1]
        outer = (a[:, :, None] * d1[:, None, :]).reshape(-1, 1, 12)
        spatial = np.matmul(outer, self._mix[frame])  # (m, 1, 6)
        Jt = spatial.reshape(-1, 3).dot(pose[:3, :3]).reshape(-1, 6)  # rows: (R^T v, R^T w)
        if self._joint is None and self.n_segments == self.n:
            return Jt.T
        out = np.zeros((6, self.n))
        out[:, self._joint_cols] = Jt.T
        return out
