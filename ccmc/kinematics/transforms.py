"""Elementary homogeneous transforms (mm, rad) and the eq. (14)-(15) frame map."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
"""Elementary transforms: translation along / rotation about the local x, y, z axes."""


def elementary(kind: str, value: float) -> Array:
    """4x4 transform of one elementary motion: ``T(axis, value mm)`` or ``R(axis, value rad)``."""
    out = np.eye(4)
    axis = "xyz".index(kind[1])
    if kind[0] == "t":
        out[axis, 3] = value
        return out
    c, s = np.cos(value), np.sin(value)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[i, i] = c
    out[j, j] = c
    out[i, j] = -s
    out[j, i] = s
    return out


def elementary_basis(kind: str) -> tuple[Array, Array, Array]:
    """Constant matrices (A0, A1, A2) with ``elementary(kind, v) = A0 + a1(v) A1 + a2(v) A2``.

    For a rotation ``a1 = cos v, a2 = sin v``; for a translation ``a1 = v, a2 = 0``. This lets
    the chain build every joint transform of a configuration in one vectorized expression.
    """
    if kind[0] == "t":
        a1 = np.zeros((4, 4))
        a1["xyz".index(kind[1]), 3] = 1.0
        return np.eye(4), a1, np.zeros((4, 4))
    at0 = elementary(kind, 0.0)
    at90 = elementary(kind, np.pi / 2)
    axis = "xyz".index(kind[1])
    a0 = np.zeros((4, 4))
    a0[axis, axis] = 1.0
    a0[3, 3] = 1.0
    a1 = at0 - a0
    a2 = at90 - a0
    return a0, a1, a2


def skew(p: Array) -> Array:
    """Cross-product matrix ``[p]`` with ``[p] @ v == np.cross(p, v)``."""
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def frame_map(T_e_f: Array) -> Array:
    """The 6x6 ``*J`` of eq. (14)-(15): maps a body twist of {e} to one of {f}.

    With ``eTf = [R | p]``: ``fJ = *J @ eJ`` where ``*J = [[R^T, R^T [p]'], [0, R^T]]`` and the
    paper's ``[p] v = v x p``. Rows and columns are ordered [v; w] (mm, rad).
    """
    R = T_e_f[:3, :3]
    p = T_e_f[:3, 3]
    out = np.zeros((6, 6))
    out[:3, :3] = R.T
    # paper's [p] v = v x p = -(p x v): the velocity of {f}'s origin is v_e + w_e x p
    out[:3, 3:] = R.T @ (-skew(p))
    out[3:, 3:] = R.T
    return out


def inverse(T: Array) -> Array:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def rotation_vector(R: Array) -> Array:
    """Axis-angle vector (rad, angle in [0, pi]) of a 3x3 rotation matrix, accurate near 0 and pi.

    The angle is ``atan2(sin, cos)`` (accurate everywhere, unlike ``arccos`` near 0 and pi).
    Near pi the skew part ``2 sin(angle) axis`` vanishes, so the axis is read from the
    symmetric part ``(R + R^T) / 2 = cos I + (1 - cos) axis axis^T`` instead.
    """
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    sin = float(np.linalg.norm(w)) / 2.0
    angle = math.atan2(sin, cos)
    if angle < 1e-7:
        return 0.5 * w  # w / (2 sin) * angle, to O(angle^3)
    if sin > 1e-3 or cos > 0.0:
        return w * (angle / (2.0 * sin))
    S = (R + R.T) / 2.0 - cos * np.eye(3)  # (1 - cos) axis axis^T
    k = int(np.argmax(np.diag(S)))
    axis = S[:, k] / math.sqrt(S[k, k] * (1.0 - cos))
    if float(np.dot(axis, w)) < 0.0:
        axis = -axis
    return axis * angle


def rotation_from_vector(v: Array) -> Array:
    """3x3 rotation matrix of an axis-angle vector (Rodrigues): ``cos a I + sin a [k] + (1 - cos a) k k'``
    for ``v = a k`` (in floats: a per-step call of the FK checks)."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    kx, ky, kz = x / angle, y / angle, z / angle
    s, c = math.sin(angle), math.cos(angle)
    half = math.sin(0.5 * angle)
    vers = 2.0 * half * half  # 1 - cos a, without its cancellation for small a
    return np.array(
        [
            [c + vers * kx * kx, vers * kx * ky - s * kz, vers * kx * kz + s * ky],
            [vers * ky * kx + s * kz, c + vers * ky * ky, vers * ky * kz - s * kx],
            [vers * kz * kx - s * ky, vers * kz * ky + s * kx, c + vers * kz * kz],
        ]
    )


def pose_displacement(T_from: Array, T_to: Array) -> Array:
    """Displacement 6-vector [x, y, z, rx, ry, rz] of ``T_to`` relative to ``T_from``.

    Expressed in the coordinates of ``T_from`` (mm, rad): translation of the origin and the
    rotation vector of ``R_from^T R_to``, the finite counterpart of a body twist.
    """
    rel = inverse(T_from) @ T_to
    out = np.empty(6)
    out[:3] = rel[:3, 3]
    out[3:] = rotation_vector(rel[:3, :3])
    return out
