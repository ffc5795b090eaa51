"""A serial chain of elementary transforms: forward kinematics and body Jacobians.

The chain is cut into *groups*: a constant transform ``C`` followed by a run of prismatic
joints (with only pure translations between them) and at most one revolute joint, whose
axis the run's joints share. The transform of a group is then affine in
``c = [1, cos q, sin q, q]``, so all of them come from one matrix-vector product
``B @ c``; the prefix products base -> end of group are one 4x4 product per group.
For the PLRCM the 8 joints make 5 groups: ``[d1 d2 d3] [theta4] [theta5] [d6 theta7] [theta8]``.

A body Jacobian column of a revolute joint with axis ``a`` through ``p`` (base
coordinates) is ``[p' x a'; a']`` with ``a' = R_f^T a`` and ``p' = R_f^T (p - p_f)``; of a
prismatic joint ``[a'; 0]``. All columns come from one gather, one 3x3 product and
``J = X1 * X2 - X3 * X4`` on gathered entries (the cross products, and ``a * 1 - 0 * 0``
for the plain entries), so a call costs a fixed number of numpy calls and no Python
loop over matrix entries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ccmc.kinematics.transforms import Array, elementary_basis

Index = NDArray[np.intp]

DENSE_GROUP_MATRIX = 1 << 16
"""Chains whose group matrix has at most this many entries (dense) multiply it dense (faster
for small chains); larger ones use its nonzeros only, so memory stays linear in the chain."""

_EYE3 = np.eye(3)
_EYE4 = np.eye(4)


class FrameKinematics(NamedTuple):
    """Pose and body Jacobian of one frame at one joint vector (a tuple: ``T, J = ...``)."""

    pose: Array
    """(4, 4) homogeneous transform, base coordinates, mm."""
    jacobian: Array
    """(6, n) body Jacobian: rows [v (mm); w (rad)] in the frame's own axes, columns per joint."""


@dataclass(frozen=True)
class FrameMount:
    """Where a named frame sits: after joint element ``segment`` (-1: the base) times ``offset``."""

    segment: int
    offset: Array


@dataclass(frozen=True)
class JointElement:
    """One joint in chain order: the constant transform before it, its axis, its index in q."""

    before: Array
    kind: str
    joint: int


@dataclass(frozen=True)
class _Frame:
    """Per-frame constants: where its pose is (a view into the buffer) and gather indices."""

    source: Array | None
    """Prefix transform the frame is mounted on (a buffer view); None for a base frame."""
    offset: Array | None
    """Fixed offset, or None when it is the identity."""
    pose: Array
    """The frame pose after :meth:`Chain.update`: a buffer view (or a constant for base frames)."""
    rows: Array
    """The pose's first three rows [R | p] (contiguous)."""
    x_index: Index
    """Flat buffer indices of X: joint axes, joint origins, the frame origin (repeated)."""
    z_index: Index
    """Indices into Y of the four factors of every Jacobian entry."""
    source_start: int
    """Offset in the flat buffer of the prefix transform the frame is mounted on (-1: the base)."""


def _groups(elements: list[JointElement], ends: set[int]) -> list[list[int]]:
    """Cut the chain into groups whose transform is affine in [1, cos q, sin q, q]."""
    groups: list[list[int]] = []
    closed = True
    for i, e in enumerate(elements):
        join = not closed and i - 1 not in ends and np.array_equal(e.before[:3, :3], _EYE3)
        if join and e.kind[0] == "r":
            # the run's prismatic axes must be the rotation axis: then they are a column of
            # the group's end rotation, which is where the Jacobian reads them
            join = all(elements[k].kind[1] == e.kind[1] for k in groups[-1])
        if join:
            groups[-1].append(i)
        else:
            groups.append([i])
        closed = e.kind[0] == "r"
    return groups


class Chain:
    """Forward kinematics and body Jacobians of a serial chain (mm, rad).

    ``elements`` are in chain order; ``joint`` is the index of each element's joint in q
    (every joint appears exactly once). ``mounts`` gives each named frame's place.
    A Chain keeps persistent buffers: it is not re-entrant (one call at a time per
    instance), and :meth:`update` overwrites what the previous call computed.
    """

    def __init__(self, elements: list[JointElement], mounts: dict[str, FrameMount], n_joints: int) -> None:
        if not elements:
            raise ValueError("a chain needs at least one joint")
        joints = sorted(e.joint for e in elements)
        if joints != list(range(n_joints)):
            raise ValueError(f"every joint 0..{n_joints - 1} must appear exactly once in the chain")
        n = self.n = n_joints
        self._parts = (list(elements), dict(mounts))
        self.mounts = dict(mounts)
        self.frame_names = tuple(mounts)
        ends = {m.segment for m in mounts.values() if m.segment >= 0}
        groups = _groups(elements, ends)
        g = self.n_groups = len(groups)
        group_of = {i: k for k, members in enumerate(groups) for i in members}

        # c = [1, cos q (n), sin q (n), q (n)]; group k's flattened transform is B_k @ c
        c = self._c = np.zeros(1 + 3 * n)
        c[0] = 1.0
        self._cos, self._sin, self._lin = c[1 : 1 + n], c[1 + n : 1 + 2 * n], c[1 + 2 * n :]
        # the group matrix B (16 g x (1 + 3n), blocks in reverse group order) is stored by its
        # rows' nonzeros (CSR), so that memory grows with the chain, not with its square; every
        # row keeps its constant column, so that no row is empty
        blocks: list[dict[int, Array]] = []
        for members in groups:
            first = elements[members[0]]
            shift = np.eye(4)
            for i in members[1:]:
                shift[:3, 3] += elements[i].before[:3, 3]  # pure translations: they commute
            M0 = first.before @ shift
            last = elements[members[-1]]
            columns: dict[int, Array] = {}
            if last.kind[0] == "r":
                A0, A1, A2 = elementary_basis(last.kind)
                columns[0] = (M0 @ A0).ravel()
                columns[1 + last.joint] = (M0 @ A1).ravel()
                columns[1 + n + last.joint] = (M0 @ A2).ravel()
            else:
                columns[0] = M0.ravel()
            for i in members:
                e = elements[i]
                if e.kind[0] == "t":
                    # d * first.before @ D with D[axis, 3] = 1: the before's axis column, as
                    # a translation (D @ rotation basis = D, so no products with cos, sin)
                    column = np.zeros(16)
                    column[np.arange(3) * 4 + 3] = first.before[:3, "xyz".index(e.kind[1])]
                    columns[1 + 2 * n + e.joint] = column
            blocks.append(columns)
        values: list[float] = []
        cols: list[int] = []
        ptr = [0]
        for columns in reversed(blocks):
            order = sorted(columns)
            for r in range(16):
                for col in order:
                    v = float(columns[col][r])
                    if v != 0.0 or col == 0:
                        values.append(v)
                        cols.append(col)
                ptr.append(len(values))
        self.group_values = np.array(values)
        """The group matrix's entries, row by row (CSR with :attr:`group_columns`, :attr:`group_rows`)."""
        self.group_columns = np.array(cols, dtype=np.intp)
        self.group_rows = np.array(ptr, dtype=np.intp)
        self._starts = self.group_rows[:-1].copy()
        self._terms = np.zeros(len(values))
        self._dense: Array | None = None
        if 16 * g * len(c) <= DENSE_GROUP_MATRIX:  # small chains: one dense product is fastest
            self._dense = np.zeros((16 * g, len(c)))
            for r in range(16 * g):
                at = slice(ptr[r], ptr[r + 1])
                self._dense[r, self.group_columns[at]] = self.group_values[at]
        # buffer blocks: [G_{g-1} .. G_1, P_0 = G_0, P_1 .. P_{g-1}, pose slot], so that the
        # group transforms are one contiguous product output and P_0 needs no copy
        buf = self._buf = np.zeros((2 * g, 4, 4))
        self._flat = buf.reshape(-1)
        self._G_out = buf[:g].reshape(-1)
        P = buf[g - 1 : 2 * g - 1]
        self._pairs = [(P[k - 1], buf[g - 1 - k], P[k]) for k in range(1, g)]
        slot = buf[2 * g - 1]

        def flat_start(k: int) -> int:
            return (g - 1 + k) * 16  # offset of P_k in the flat buffer

        # X rows (gathered from the buffer): each joint's axis (n) and origin (n), and the
        # frame origin repeated (n) so that the origins relative to it take one subtraction
        base_x = np.zeros((3 * n, 3), dtype=np.intp)
        movable_group = np.empty(n, dtype=np.intp)
        revolute = np.zeros(n, dtype=bool)
        for i, e in enumerate(elements):
            k = group_of[i]
            col = "xyz".index(e.kind[1])
            start = flat_start(k)
            base_x[e.joint] = start + np.arange(3) * 4 + col
            base_x[n + e.joint] = start + np.arange(3) * 4 + 3
            movable_group[e.joint] = k
            revolute[e.joint] = e.kind[0] == "r"
        self.joint_group = movable_group
        """Group of each joint (a frame on group k moves with the joints of groups <= k)."""
        self.revolute = revolute
        self.axis_index = base_x[:n].copy()
        """Flat buffer indices of each joint's axis (base coordinates) after :meth:`update`."""
        self.origin_index = base_x[n : 2 * n].copy()
        """Flat buffer indices of each joint's origin (base coordinates) after :meth:`update`."""
        self._X = np.empty((3 * n, 3))
        self._X_axes_origins, self._X_origins, self._X_frame = self._X[: 2 * n], self._X[n : 2 * n], self._X[2 * n :]
        # Y = X[:2n] @ pose[:3]: rows [R^T a, a . p_f] and [R^T (p - p_f), ...] (the 4th column
        # is not used; pose[:3] is contiguous, pose[:3, :3] is not and costs a copy), then a 0, a 1
        self._Y = np.zeros(8 * n + 2)
        zero, one = 8 * n, 8 * n + 1
        self._Y[one] = 1.0
        self._Y_rows = self._Y[: 8 * n].reshape(2 * n, 4)
        self._Z = np.empty((2, 2, 6, n))
        self._W = np.empty((2, 6, n))
        self._Z0, self._Z1, self._W0, self._W1 = self._Z[0], self._Z[1], self._W[0], self._W[1]

        self._frames: dict[str, _Frame] = {}
        self._frame_group: dict[str, int] = {}
        for name, mount in mounts.items():
            identity = bool(np.array_equal(mount.offset, _EYE4))
            offset = None if identity else np.array(mount.offset, dtype=float)
            if mount.segment < 0:
                pose = np.array(mount.offset, dtype=float)
                pose.setflags(write=False)
                self._frames[name] = _Frame(None, None, pose, pose[:3], base_x, np.full((2, 2, 6, n), zero), -1)
                continue
            k = group_of[mount.segment]
            pose = P[k] if identity else slot
            x_index = base_x.copy()
            x_index[2 * n :] = (flat_start(k) if identity else (2 * g - 1) * 16) + np.arange(3) * 4 + 3
            # J = Z[0, 0] * Z[1, 0] - Z[0, 1] * Z[1, 1]: Z holds entries of Y gathered by z_index
            z = np.full((2, 2, 6, n), zero, dtype=np.intp)
            for j in range(n):
                if movable_group[j] > k:
                    continue  # a joint after the frame does not move it
                a = 4 * j + np.arange(3)
                if revolute[j]:
                    p = 4 * (n + j) + np.arange(3)
                    for r in range(3):
                        r1, r2 = (r + 1) % 3, (r + 2) % 3
                        z[:, 0, r, j] = p[r1], a[r2]  # v = p' x a'
                        z[:, 1, r, j] = p[r2], a[r1]
                        z[:, 0, 3 + r, j] = a[r], one  # w = a'
                else:
                    z[:, 0, :3, j] = a, np.full(3, one)  # v = a', w = 0
            self._frames[name] = _Frame(P[k], offset, pose, pose[:3], x_index, z, flat_start(k))
            self._frame_group[name] = k

    def copy(self) -> Chain:
        """A chain with the same kinematics and buffers of its own (one per thread or controller)."""
        elements, mounts = self._parts
        return Chain(elements, mounts, self.n)

    @property
    def elements(self) -> tuple[JointElement, ...]:
        """The joint elements in chain order, as built (each joint's constant transform before it)."""
        return tuple(self._parts[0])

    def frame_group(self, frame: str) -> int:
        """The group ``frame`` is mounted on (-1: the base)."""
        return self._frame_group.get(frame, -1)

    def update(self, q: Array) -> None:
        """Forward kinematics at joint vector ``q`` (checked, length n) into the buffers."""
        np.cos(q, out=self._cos)
        np.sin(q, out=self._sin)
        self._lin[:] = q
        if self._dense is not None:
            self._dense.dot(self._c, out=self._G_out)
        else:
            self._c.take(self.group_columns, out=self._terms)
            self._terms *= self.group_values
            np.add.reduceat(self._terms, self._starts, out=self._G_out)
        for prev, G, out in self._pairs:
            prev.dot(G, out=out)

    def _place(self, f: _Frame) -> Array:
        """The frame's pose at the last update, computed into the buffer if it has an offset."""
        if f.offset is not None:
            assert f.source is not None
            f.source.dot(f.offset, out=f.pose)
        return f.pose

    def _jacobian(self, f: _Frame) -> Array:
        """Body Jacobian of a frame whose pose :meth:`_place` has just put in place."""
        if f.source is None:
            return np.zeros((6, self.n))
        self._flat.take(f.x_index, out=self._X, mode="clip")
        np.subtract(self._X_origins, self._X_frame, out=self._X_origins)
        self._X_axes_origins.dot(f.rows, out=self._Y_rows)
        self._Y.take(f.z_index, out=self._Z, mode="clip")
        np.multiply(self._Z0, self._Z1, out=self._W)
        return np.subtract(self._W0, self._W1)

    def frame_pose(self, frame: str) -> Array:
        """4x4 pose of ``frame`` (base coordinates, mm) at the last :meth:`update` (a new array)."""
        return self._place(self._frames[frame]).copy()

    def frame_jacobian(self, frame: str) -> Array:
        """Body Jacobian (6, n) of ``frame`` at the last :meth:`update` (a new array).

        Rows [v (mm); w (rad)] in the frame's own axes; columns in joint order.
        """
        f = self._frames[frame]
        self._place(f)
        return self._jacobian(f)

    def pose_jacobian(self, q: Array, frame: str) -> FrameKinematics:
        """Pose (4, 4) and body Jacobian (6, n) of ``frame`` at ``q`` from one FK pass."""
        self.update(q)
        f = self._frames[frame]
        pose = self._place(f).copy()
        return FrameKinematics(pose, self._jacobian(f))
