"""The classical baseline: resolved-rate pseudoinverse control, eq. (1) of the paper.

``dq = J+ dx + (I - J+ J) z`` with ``J`` the body Jacobian of the task's command frame and
``z`` the gradient of a joint-centring criterion (Liegeois' joint-limit avoidance, the
paper's reference [11]). It has the same ``step(q, command) -> StepResult`` interface as
:class:`ccmc.Controller` but checks no constraint at all: every step "moves", so a
simulation can count the joint-limit and Table I violations it commits (see
:mod:`ccmc.reproduce`). It exists to show what ccmc adds, never to drive a robot.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.result import StepResult
from ccmc.robot import Robot
from ccmc.spec.task import TaskSpec
from ccmc.task_file import Task

DEFAULT_CENTRING_GAIN = 0.01
"""alpha of ``z = alpha * grad Phi``: 1% of each joint's offset from mid-range per step."""


class PinvController:
    """Resolved-rate control ``dq = J+ dx_d + (I - J+ J) z`` of the command frame (mm, rad).

    ``z = -gain * (q - q_mid)`` is the gradient of the joint-centring criterion
    ``Phi(q) = -1/2 sum ((q_i - q_mid_i) / h_i)^2`` (``h_i`` half of joint i's range) taken in
    the metric of the joint ranges, so it has the units of q. Locked and passive joints are
    not used (their columns are dropped), as a locked axis is held by its brake, not by a
    constraint. Joint limits and the task's constraints are never checked.
    """

    kind = "pinv"

    def __init__(self, robot: Robot, task: Task | TaskSpec, *, gain: float = DEFAULT_CENTRING_GAIN) -> None:
        spec = task.spec if isinstance(task, Task) else task
        self.robot = robot
        self.command_frame = robot.check_frame(spec.command)
        if not np.isfinite(gain) or gain < 0:
            raise InputError(f"the centring gain must be a finite number >= 0, got {gain!r}")
        self.gain = float(gain)
        self.free = np.flatnonzero(~robot.locked & ~robot.passive)
        finite = np.isfinite(robot.lower) & np.isfinite(robot.upper)
        self.q_mid = 0.5 * (np.where(finite, robot.lower, 0.0) + np.where(finite, robot.upper, 0.0))
        self._centred = finite[self.free]
        self._eye = np.eye(len(self.free))

    def step(self, q: Any, command: Any) -> StepResult:
        """One resolved-rate step: always status ``ok`` (nothing is checked), dq in joint units."""
        t0 = time.perf_counter()
        try:
            qv = self.robot.check_q(q)
            cmd = np.asarray(command, dtype=float)
            if cmd.shape != (6,) or not np.all(np.isfinite(cmd)):
                raise InputError(f"command must be 6 finite numbers [x, y, z, rx, ry, rz], got {command!r}")
        except (InputError, TypeError, ValueError) as exc:
            return StepResult(dq=np.zeros(self.robot.n), status="invalid-input", message=str(exc))
        ts = time.perf_counter()
        J = self.robot.jacobian(qv, self.command_frame)
        dq = self._solve(J, qv, cmd)
        solve_time = time.perf_counter() - ts
        return StepResult(
            dq=dq,
            status="ok",
            message="pseudoinverse step: constraints not checked",
            achieved=J @ dq,
            solve_time=solve_time,
            step_time=time.perf_counter() - t0,
        )

    def _solve(self, J: Array, q: Array, cmd: Array) -> Array:
        Jf = J[:, self.free]
        Jp = np.linalg.pinv(Jf)
        z = np.where(self._centred, -self.gain * (q[self.free] - self.q_mid[self.free]), 0.0)
        dq = np.zeros(self.robot.n)
        dq[self.free] = Jp @ cmd + (self._eye - Jp @ Jf) @ z
        return dq
