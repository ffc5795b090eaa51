"""Finite differences of the quantities the terms constrain or minimize, from FK alone.

The per-kind tests (tests/terms/) check each term's rows in the loaded step against these:
nothing here reads a Jacobian, a block or a layout of ccmc's; only ``robot.fk`` (poses at
q + h e_j), numpy and scipy's rotation vector.

* :func:`frame_jacobian`: column j is the central difference of the frame's body-frame
  displacement between q - h e_j and q + h e_j, ``[R^T (p' - p); rotvec(R^T R')]``, with R, p
  the frame's pose at q;
* :func:`carried`: eq. (14)-(15) by its meaning: the displacement of a frame that moves
  rigidly with the command frame when the command frame moves by ``s dx_d``, d/ds at 0;
* :func:`derivative`: the central difference of any function of q (the rcm's port offset,
  the upright angle).

Step ``H`` = 1e-5 (mm or rad): the truncation error ``h^2 |f'''| / 6`` and the rounding
error ``eps |f| / h`` are both ~1e-9 of the rows' scale on the shipped robots (lever arms of
a few hundred mm), three orders below :data:`RTOL`. :func:`derivative` also measures its own
error (against the difference with step 2h) and asserts it is below ``RTOL / 10``, so the
tolerance is the finite differences' error with room, not a number picked to pass.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from ccmc import Robot

H = 1e-5
"""Finite-difference step (mm for prismatic joints, rad for revolute ones)."""
RTOL = 1e-6
"""Relative tolerance of a row against its finite difference (per row: of its largest entry, or 1)."""


def displacement(T0: np.ndarray, T1: np.ndarray) -> np.ndarray:
    """The body-frame displacement (6: mm, rad) from pose T0 to pose T1, in T0's axes:
    ``[R0^T (p1 - p0); rotation vector of R0^T R1]``."""
    R0 = T0[:3, :3]
    v = R0.T @ (T1[:3, 3] - T0[:3, 3])
    w = Rotation.from_matrix(R0.T @ T1[:3, :3]).as_rotvec()
    return np.concatenate((v, w))


def derivative(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float = H) -> np.ndarray:
    """(m, len(x)) central differences of ``f`` (values (m,)) at ``x``, column j from
    ``f(x +- h e_j)``; asserts that their error, estimated from step 2h, is below RTOL / 10
    of each row's scale."""
    x = np.asarray(x, dtype=float)
    cols, coarse = [], []
    for j in range(len(x)):
        e = np.zeros(len(x))
        e[j] = 1.0
        cols.append((f(x + h * e) - f(x - h * e)) / (2 * h))
        coarse.append((f(x + 2 * h * e) - f(x - 2 * h * e)) / (4 * h))
    D, D2 = np.array(cols).T, np.array(coarse).T
    error = np.abs(D2 - D) / 3.0  # Richardson: D's truncation error is (D2 - D) / 3
    scale = np.maximum(np.abs(D).max(axis=1, initial=0.0), 1.0)[:, None]
    assert np.all(error <= 0.1 * RTOL * scale), f"finite differences too coarse: error {error.max():.3g}"
    return D


def frame_jacobian(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """(6, n) body Jacobian of ``frame`` at ``q`` by central differences of its displacement
    (``joints``: the identity)."""
    if frame == "joints":
        return np.eye(robot.n)
    T0 = robot.fk(q, frame)
    return derivative(lambda x: displacement(T0, robot.fk(x, frame)), q)


def moved_with(robot: Robot, q: np.ndarray, command_frame: str, frame: str, twist: np.ndarray) -> np.ndarray:
    """The pose of ``frame`` after the command frame moves by the small body ``twist`` (6, in
    its own axes) and ``frame`` moves rigidly with it."""
    Tc, Tf = robot.fk(q, command_frame), robot.fk(q, frame)
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec(twist[3:]).as_matrix()
    step[:3, 3] = twist[:3]
    return Tc @ step @ np.linalg.inv(Tc) @ Tf


def carried(robot: Robot, q: np.ndarray, command_frame: str, frame: str, command: np.ndarray) -> np.ndarray:
    """eq. (14)-(15) from its meaning: d/ds at 0 of the displacement of ``frame`` (its axes)
    when it moves rigidly with the command frame displaced by ``s command``."""
    Tf = robot.fk(q, frame)
    cmd = np.asarray(command, dtype=float)
    return derivative(lambda s: displacement(Tf, moved_with(robot, q, command_frame, frame, s[0] * cmd)), np.zeros(1))[
        :, 0
    ]


def target(
    robot: Robot, q: np.ndarray, command: np.ndarray, command_frame: str, frame: str, kind: object
) -> np.ndarray:
    """A frame term's target (6 or n), by the task file's meaning: ``command`` (the command
    vector itself), ``carried`` (:func:`carried`), ``zero``, or a constant list."""
    size = robot.n if frame == "joints" else 6
    if kind == "zero":
        return np.zeros(size)
    if kind == "command":
        return np.asarray(command, dtype=float)
    if kind == "carried":
        return (
            np.asarray(command, dtype=float)
            if frame == command_frame
            else carried(robot, q, command_frame, frame, command)
        )
    return np.asarray(kind, dtype=float)


def wrap(angle: float) -> float:
    """``angle`` in [-pi, pi] (rad)."""
    return math.remainder(angle, 2.0 * math.pi)


def assert_rows(actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = RTOL) -> None:
    """``actual`` equals ``expected`` row by row, to ``rtol`` of each row's largest entry (or 1)."""
    actual = np.atleast_2d(np.asarray(actual, dtype=float))
    expected = np.atleast_2d(np.asarray(expected, dtype=float))
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, expected {expected.shape}"
    scale = np.maximum(np.abs(expected).max(axis=1, initial=0.0), 1.0)
    err = np.abs(actual - expected).max(axis=1, initial=0.0)
    bad = np.flatnonzero(err > rtol * scale)
    assert not len(bad), (
        f"{what}: row {bad[0]} differs by {err[bad[0]]:.3g} (> {rtol:.0e} x {scale[bad[0]]:.3g}):\n"
        f"  actual   {actual[bad[0]]}\n  expected {expected[bad[0]]}"
    )
