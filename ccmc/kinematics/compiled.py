"""Compiled loops of the chain's forward kinematics (numba, with ``ccmc[fast]``).

The same arithmetic as :class:`~ccmc.kinematics.chain.Chain` and
:class:`~ccmc.kinematics.stack.FrameStack` (the reference every test holds these against):
FK of the group matrix (its nonzeros, row by row), the prefix products, each frame's pose and
body Jacobian, and the rotation vector of a rotation matrix. They read the buffers of a
:class:`~ccmc.problem.StepProblem`, laid out by :mod:`ccmc.kernels`.
"""

from __future__ import annotations

import math

import numpy as np

from ccmc.jit import njit


@njit(cache=True)
def fk(q, cvec, Bc, flat, g, ptr, col):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Chain.update: c = [1, cos q, sin q, q]; group transforms B c (B's nonzeros: row
    ``r`` holds ``Bc[ptr[r]:ptr[r + 1]]`` at columns ``col[...]``); prefix products."""
    n = q.shape[0]
    cvec[0] = 1.0
    for j in range(n):
        cvec[1 + j] = math.cos(q[j])
        cvec[1 + n + j] = math.sin(q[j])
        cvec[1 + 2 * n + j] = q[j]
    for r in range(ptr.shape[0] - 1):
        acc = 0.0
        for t in range(ptr[r], ptr[r + 1]):
            acc += Bc[t] * cvec[col[t]]
        flat[r] = acc
    for k in range(1, g):
        prev = (g - 2 + k) * 16
        G = (g - 1 - k) * 16
        out = (g - 1 + k) * 16
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for t in range(4):
                    acc += flat[prev + 4 * i + t] * flat[G + 4 * t + j]
                flat[out + 4 * i + j] = acc


@njit(cache=True)
def poses(flat, src_index, offsets, base_poses, frame_group, poses):  # type: ignore[no-untyped-def]  # pragma: no cover
    F = poses.shape[0]
    for f in range(F):
        if frame_group[f] < 0:
            for i in range(4):
                for j in range(4):
                    poses[f, i, j] = base_poses[f, i, j]
            continue
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for t in range(4):
                    acc += flat[src_index[16 * f + 4 * i + t]] * offsets[f, t, j]
                poses[f, i, j] = acc


@njit(cache=True)
def jacobians(flat, poses, axis_index, origin_index, revolute, joint_group, frame_group, J):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Body Jacobians [R'((o - p) x a); R'a] (revolute) or [R'a; 0] (prismatic) per frame."""
    F = poses.shape[0]
    n = axis_index.shape[0]
    for f in range(F):
        row = 6 * f
        for j in range(n):
            if frame_group[f] < 0 or joint_group[j] > frame_group[f]:
                for r in range(6):
                    J[row + r, j] = 0.0
                continue
            a0 = flat[axis_index[j, 0]]
            a1 = flat[axis_index[j, 1]]
            a2 = flat[axis_index[j, 2]]
            ax = poses[f, 0, 0] * a0 + poses[f, 1, 0] * a1 + poses[f, 2, 0] * a2
            ay = poses[f, 0, 1] * a0 + poses[f, 1, 1] * a1 + poses[f, 2, 1] * a2
            az = poses[f, 0, 2] * a0 + poses[f, 1, 2] * a1 + poses[f, 2, 2] * a2
            if revolute[j]:
                d0 = flat[origin_index[j, 0]] - poses[f, 0, 3]
                d1 = flat[origin_index[j, 1]] - poses[f, 1, 3]
                d2 = flat[origin_index[j, 2]] - poses[f, 2, 3]
                px = poses[f, 0, 0] * d0 + poses[f, 1, 0] * d1 + poses[f, 2, 0] * d2
                py = poses[f, 0, 1] * d0 + poses[f, 1, 1] * d1 + poses[f, 2, 1] * d2
                pz = poses[f, 0, 2] * d0 + poses[f, 1, 2] * d1 + poses[f, 2, 2] * d2
                J[row, j] = py * az - pz * ay
                J[row + 1, j] = pz * ax - px * az
                J[row + 2, j] = px * ay - py * ax
                J[row + 3, j] = ax
                J[row + 4, j] = ay
                J[row + 5, j] = az
            else:
                J[row, j] = ax
                J[row + 1, j] = ay
                J[row + 2, j] = az
                J[row + 3, j] = 0.0
                J[row + 4, j] = 0.0
                J[row + 5, j] = 0.0


@njit(cache=True)
def rotation_vector(R, out, at):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    wx = R[2, 1] - R[1, 2]
    wy = R[0, 2] - R[2, 0]
    wz = R[1, 0] - R[0, 1]
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    sin = math.sqrt(wx * wx + wy * wy + wz * wz) / 2.0
    angle = math.atan2(sin, cos)
    if angle < 1e-7:
        out[at], out[at + 1], out[at + 2] = 0.5 * wx, 0.5 * wy, 0.5 * wz
        return
    if sin > 1e-3 or cos > 0.0:
        s = angle / (2.0 * sin)
        out[at], out[at + 1], out[at + 2] = wx * s, wy * s, wz * s
        return
    # near pi: the axis from the symmetric part (1 - cos) axis axis^T
    best, kk = -1.0, 0
    for i in range(3):
        d = R[i, i] - cos
        if d > best:
            best, kk = d, i
    norm = math.sqrt(best * (1.0 - cos))
    ax = np.empty(3)
    for i in range(3):
        ax[i] = ((R[i, kk] + R[kk, i]) / 2.0 - (cos if i == kk else 0.0)) / norm
    if ax[0] * wx + ax[1] * wy + ax[2] * wz < 0.0:
        ax = -ax
    out[at], out[at + 1], out[at + 2] = ax[0] * angle, ax[1] * angle, ax[2] * angle


