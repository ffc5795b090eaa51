"""Section VI's upright camera: the projected angle between a world "up" and a frame's y-axis.

The angle phi is measured in the frame's image plane (its x-y plane, perpendicular to the
view axis z): ``phi = atan2(-(u . x_f), u . y_f)`` with ``u`` the world up and ``x_f, y_f``
the frame's axes, so phi = 0 when the image's y-axis points up and a rotation of the frame by
``a`` about its own z-axis changes phi by ``-a``. Per step it is linearized through the
frame's rotational Jacobian rows, ``dphi = g . (J_w dq)``, and used as a one-row objective
(:class:`~ccmc.terms.objective.FrameObjective`) or a two-sided bound
(:class:`~ccmc.terms.interval.IntervalConstraint`) on ``phi + dphi - angle``.
"""

from __future__ import annotations

import math

import numpy as np

from ccmc.kinematics.transforms import Array, rotation_from_vector
from ccmc.terms.frame import BoundFn, FrameRows
from ccmc.terms.interval import IntervalConstraint
from ccmc.terms.state import StepState

LEVEL_TOL = 1e-3
"""|projection of up onto the image plane| below which the angle is undefined (looking along up)."""


def projected_angle(R_base_frame: Array, up_base: Array) -> float:
    """phi (rad, in (-pi, pi]): angle from the frame's y-axis to the projected up, about z."""
    u = R_base_frame.T @ up_base
    return math.atan2(-u[0], u[1])


def angle_gradient(R_base_frame: Array, up_base: Array) -> Array | None:
    """d phi / d w (3,): the change of phi per body rotation w of the frame (its own axes).

    With u = R^T up = (a, b, c) in frame coordinates and rho^2 = a^2 + b^2:
    ``dphi = (a c w_x + b c w_y - rho^2 w_z) / rho^2``. None when rho < LEVEL_TOL (the view
    axis is along up and the horizon undefined).
    """
    u = R_base_frame.T @ up_base
    rho2 = u[0] * u[0] + u[1] * u[1]
    if rho2 < LEVEL_TOL * LEVEL_TOL:
        return None
    return np.array([u[0] * u[2] / rho2, u[1] * u[2] / rho2, -1.0])


def wrap(angle: float) -> float:
    """``angle`` wrapped into [-pi, pi] (rad)."""
    return math.remainder(angle, 2.0 * math.pi)


class UprightRows(FrameRows):
    """The one row ``dphi = g J_w dq`` of ``frame`` with target ``angle - phi`` (rad).

    The error ``J dq - target`` is then the projected angle's error after the step,
    ``phi + dphi - angle``. With ``follow_command`` the target is the command's own change of
    phi (the command's rotation carried into the frame), so the angle turns only as commanded.
    When the view axis is along up the row and its target are zero (no horizon to keep).
    """

    frame_dofs = False
    """The row is not a DOF of the frame: the controller's rank check of frame DOF skips it."""

    def __init__(self, frame: str, up_base: Array, angle: float, n: int, follow_command: bool = False) -> None:
        super().__init__(frame, np.array([0], dtype=np.intp), "zero", None, 1)
        up = np.asarray(up_base, dtype=float)
        self.up = up / math.hypot(*up)  # hypot: no overflow for huge entries
        self.angle = float(angle)
        self.follow_command = follow_command
        self.phi = 0.0
        """phi at the last update (rad)."""
        self.level = True
        """False when the last update found the view axis along up (the row is zero)."""
        self._row = np.zeros((1, n))
        self._target = np.zeros(1)
        self._state: StepState | None = None

    def _refresh(self, state: StepState) -> None:
        if state is self._state:
            return
        self._state = state
        R = state.poses[self.frame][:3, :3]
        g = angle_gradient(R, self.up)
        self.phi = projected_angle(R, self.up)
        self.level = g is not None
        if g is None:
            self._row[:] = 0.0
            self._target[0] = 0.0
            return
        g.dot(state.jacobians[self.frame][3:], out=self._row[0])
        if self.follow_command:
            self._target[0] = float(g @ state.carried(self.frame)[3:])
        else:
            self._target[0] = wrap(self.angle - self.phi)

    def jacobian(self, state: StepState) -> Array:
        self._refresh(state)
        return self._row

    def target(self, state: StepState) -> Array:
        self._refresh(state)
        return self._target

    def error_after(self, displacement: Array) -> float:
        """The projected angle's error (rad) after the frame moves by ``displacement`` (6, own axes)."""
        if not self.level:
            return 0.0
        assert self._state is not None
        R = self._state.poses[self.frame][:3, :3] @ rotation_from_vector(displacement[3:])
        return wrap(projected_angle(R, self.up) - self.phi - float(self._target[0]))


class UprightConstraint(IntervalConstraint):
    """``lower <= phi + dphi - angle <= upper`` (rad): the interval rows of :class:`UprightRows`."""

    def __init__(self, name: str, rows: UprightRows, n: int, lower: BoundFn, upper: BoundFn) -> None:
        super().__init__(name, rows, ["angle"], ["rad"], n, lower, upper)
        self.upright = rows

    def nonlinear_violation(self, displacement: Array) -> float:
        """How far the actual projected angle ends up outside the bound (rad)."""
        e = self.upright.error_after(displacement)
        hi = self.h_value[0] - float(self.upright._target[0])
        lo = -self.h_value[1] - float(self.upright._target[0])
        return max(0.0, e - hi, lo - e)
