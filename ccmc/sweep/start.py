"""Start joints of a run: joint values set directly, then frames moved to start poses by IK.

A ``pose`` axis gives a frame's start pose as an offset (x .. rz, mm and rad, in the frame's
own axes) from its pose at the run's start joints. The joints that reach it are found by
damped least squares on the frame's body Jacobian over the free joints (not locked, not
passive), clipped to the joint limits at every iteration: deterministic, so the same run
always starts from the same q. A pose it cannot reach within the limits is a
:class:`StartError`, and the run is an error row that says how far it got.
"""

from __future__ import annotations

import numpy as np

from ccmc.errors import CcmcError
from ccmc.kinematics.transforms import Array, pose_displacement
from ccmc.robot import Robot
from ccmc.simulate import displaced

IK_ITERATIONS = 200
"""Most damped least-squares iterations for one start pose."""
IK_TOL_MM = 1e-9
IK_TOL_RAD = 1e-11
IK_DAMPING = 1e-6
"""Damping (mm or rad) of the least-squares step: keeps a near-singular step bounded."""


class StartError(CcmcError):
    """A start pose that the robot does not reach within its limits."""


def start_joints(
    robot: Robot, start: tuple[tuple[str, float], ...], pose: tuple[tuple[str, tuple[float, ...]], ...]
) -> Array:
    """The run's q0: the robot's home, ``start`` joint values set, then each ``pose`` reached by IK."""
    q = np.array(robot.home, dtype=float)
    for joint, value in start:
        q[robot.joint_index(joint)] = value
    for frame, offset in pose:
        q = reach(robot, q, frame, np.array(offset, dtype=float))
    return q


def reach(robot: Robot, q0: Array, frame: str, offset: Array) -> Array:
    """Joints near ``q0`` that put ``frame`` at its pose at q0 moved by ``offset`` (body axes)."""
    target = displaced(robot.fk(q0, frame), offset)
    free = np.flatnonzero(~robot.locked & ~robot.passive)
    lo, hi = robot.limits
    q = q0.copy()
    error = np.zeros(6)
    for _ in range(IK_ITERATIONS):
        T, J = robot.fk_jacobian(q, frame)
        error = pose_displacement(T, target)
        if np.linalg.norm(error[:3]) <= IK_TOL_MM and np.linalg.norm(error[3:]) <= IK_TOL_RAD:
            return q
        Jf = J[:, free]
        step = Jf.T @ np.linalg.solve(Jf @ Jf.T + IK_DAMPING**2 * np.eye(6), error)
        q[free] = np.clip(q[free] + step, lo[free], hi[free])
    raise StartError(
        f"start pose of frame '{frame}' (offset {np.round(offset, 6).tolist()}) not reached within the joint "
        f"limits: {np.linalg.norm(error[:3]):.3g} mm, {np.linalg.norm(error[3:]):.3g} rad away after "
        f"{IK_ITERATIONS} iterations"
    )
