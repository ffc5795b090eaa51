"""Passive joints: where a port puts them, for simulating a passive wrist (the paper's HISAR).

The controller cannot command passive joints; in each step's QP they are unknowns tied to the
active joints by an ``rcm`` (fulcrum) constraint, and their ``dq`` is the *predicted* passive
motion. On the real robot they settle wherever the port pushes the instrument shaft.
:func:`settle_passive` computes that configuration (the shaft exactly through the port, the
active joints unchanged) and :func:`commanded` the part of a step a servo loop executes.
"""

from __future__ import annotations

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.robot import Robot
from ccmc.terms.rcm import port_offset


def commanded(robot: Robot, dq: Array) -> Array:
    """``dq`` with the passive joints zeroed: what is sent to the servos (mm, rad)."""
    out = np.array(dq, dtype=float)
    out[robot.passive] = 0.0
    return out


def settle_passive(
    robot: Robot, q: Array, frame: str, port_base: Array, tol: float = 1e-9, max_iter: int = 50
) -> Array:
    """``q`` with its passive joints moved so that the z-axis of ``frame`` passes through the port.

    Gauss-Newton on the port's lateral offset from the shaft (mm), over the passive joints
    only (the linearization of :class:`~ccmc.terms.rcm.PortRows`). Raises :class:`InputError`
    if the robot has no passive joints, or if the port cannot be reached within ``max_iter``
    iterations (joint limits are not applied: the port decides where a passive joint goes).
    """
    passive = np.flatnonzero(robot.passive)
    if passive.size == 0:
        raise InputError(f"robot '{robot.name}' has no passive joints")
    port = np.asarray(port_base, dtype=float)
    out = robot.check_q(q).copy()
    for _ in range(max_iter):
        T, J = robot.fk_jacobian(out, frame)
        c = T[:3, :3].T @ (port - T[:3, 3])
        if np.hypot(c[0], c[1]) <= tol:
            return out
        M = np.array([[0.0, c[2], -c[1]], [-c[2], 0.0, c[0]]])
        A = (J[:2] + M @ J[3:])[:, passive]
        step, *_ = np.linalg.lstsq(A, c[:2], rcond=None)
        out[passive] += step
    distance = float(np.linalg.norm(port_offset(robot.fk(out, frame), port)))
    raise InputError(
        f"the passive joints of '{robot.name}' do not bring frame '{frame}' through the port "
        f"({distance:.3g} mm off after {max_iter} iterations); is the port within reach of the shaft?"
    )
