"""Section VI's upright camera: the projected angle between a world "up" and a frame's y-axis.

The angle phi is measured in the frame's image plane (its x-y plane, perpendicular to the
view axis z): ``phi = atan2(-(u . x_f), u . y_f)`` with ``u`` the world up and ``x_f, y_f``
the frame's axes, so phi = 0 when the image's y-axis points up and a rotation of the frame by
``a`` about its own z-axis changes phi by ``-a``. Per step it is linearized through the
frame's rotational Jacobian rows, ``dphi = g . (J_w dq)``, and used as a one-row objective
(:class:`~ccmc.terms.objective.FrameObjective`) or a two-sided bound
(:class:`~ccmc.terms.interval.IntervalConstraint`) on ``phi + dphi - angle``: the rows are
:class:`UprightRows`, written each step; the objective and the interval are the usual ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.kinematics.transforms import Array, rotation_from_vector
from ccmc.spec.task import UprightObjectiveSpec, UprightSpec
from ccmc.terms.bound import constant_bound
from ccmc.terms.interval import IntervalConstraint
from ccmc.terms.objective import FrameObjective
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import StepRows

if TYPE_CHECKING:
    from ccmc.problem import StepView
    from ccmc.resolve import Resolver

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


class _HorizonNow:
    """This step's frame rotation (``R``), projected angle (``phi``, rad), whether the view axis
    is off up (``level``) and the row's target (``target``, rad): per-step values of a sealed
    source, written without checks."""

    __slots__ = ("R", "level", "phi", "target")

    def __init__(self) -> None:
        self.R: Array = np.eye(3)
        self.phi = 0.0
        self.level = True
        self.target = 0.0


class UprightRows(StepRows):
    """The one row ``dphi = g J_w dq`` of ``frame`` with target ``angle - phi`` (rad).

    The error ``J dq - target`` is then the projected angle's error after the step,
    ``phi + dphi - angle``. With ``follow_command`` the target is the command's own change of
    phi (the command's rotation carried into the frame), so the angle turns only as commanded.
    When the view axis is along up the row and its target are zero (no horizon to keep).
    """

    FIXED = frozenset({"frame", "size", "up", "angle", "follow_command"})

    def __init__(self, frame: str, up_base: Array, angle: float, follow_command: bool = False) -> None:
        self.frame = frame
        self.size = 1
        up = np.asarray(up_base, dtype=float)
        self.up = up / math.hypot(*up)  # hypot: no overflow for huge entries
        self.angle = float(angle)
        self.follow_command = follow_command
        self._now = _HorizonNow()
        self.seal()

    @property
    def phi(self) -> float:
        """phi at the last step (rad)."""
        return float(self._now.phi)

    @property
    def level(self) -> bool:
        """False when the last step found the view axis along up (the row is zero)."""
        return bool(self._now.level)

    def write(self, step: StepView, J: Array, t: Array) -> None:
        now = self._now
        R = step.pose(self.frame)[:3, :3]
        now.R = R.copy()
        ux, uy, uz = self.up.dot(R).tolist()  # R^T up, the world up in the frame's axes
        now.phi = math.atan2(-ux, uy)
        rho2 = ux * ux + uy * uy
        now.level = rho2 >= LEVEL_TOL * LEVEL_TOL
        if not now.level:  # the view axis is along up: no horizon to keep
            J[:] = 0.0
            t[0] = now.target = 0.0
            return
        g = np.array([ux * uz / rho2, uy * uz / rho2, -1.0])  # d phi / d w (angle_gradient)
        g.dot(step.jacobian(self.frame)[3:], out=J[0])
        if self.follow_command:
            now.target = float(g.dot(step.carried(self.frame)[3:]))
        else:
            now.target = wrap(self.angle - now.phi)
        t[0] = now.target

    def actual_error(self, displacement: Array) -> Array:
        """The projected angle's error (rad) after the frame moves by ``displacement`` (6, own axes)."""
        now = self._now
        if not now.level:
            return np.zeros(1)
        R = now.R @ rotation_from_vector(displacement[3:])
        return np.array([wrap(projected_angle(R, self.up) - now.phi - now.target)])

def _rows(res: Resolver, spec: UprightObjectiveSpec | UprightSpec, path: PathKey) -> Callable[[], UprightRows] | None:
    if not res.frame(spec.frame, (*path, "frame"), cartesian="upright"):
        return None
    follow = spec.angle == "command"
    angle = 0.0 if follow else res.number(spec.angle, "rad", (*path, "angle"))
    if angle is None:
        return None
    up, frame, goal = np.asarray(spec.up, dtype=float), spec.frame, angle
    return lambda: UprightRows(frame, up, goal, follow_command=follow)


@builds(UprightObjectiveSpec)
def build_upright_objective(res: Resolver, spec: UprightObjectiveSpec, path: PathKey) -> Build | None:
    """``{kind: upright, frame, up, angle, weights}`` in objectives: ``w (phi + dphi - angle)``."""
    rows = _rows(res, spec, path)
    raw: list[Any] = spec.weights if isinstance(spec.weights, list) else [spec.weights]
    if len(raw) != 1:
        res.error((*path, "weights"), f"the upright angle is one DOF: give one weight, got {len(raw)}")
        return None
    w = res.weights(raw, 1.0, "upright", 1, path)
    if rows is None or w is None:
        return None
    make, n, weights = rows, res.robot.n, w
    return Build("upright", lambda name: FrameObjective(name, make(), weights, n, np.ones(1)))


@builds(UprightSpec)
def build_upright_constraint(res: Resolver, spec: UprightSpec, path: PathKey) -> Build | None:
    """``{kind: upright, frame, up, angle, bound}`` in constraints: ``|phi + dphi - angle| <= bound``."""
    rows = _rows(res, spec, path)
    bound = res.number(spec.bound, "rad", (*path, "bound"))
    if bound is not None and bound < 0:
        res.error((*path, "bound"), f"bound must be >= 0, got {bound}")
        return None
    if rows is None or bound is None:
        return None
    make, n = rows, res.robot.n
    hi, lo = constant_bound([bound]), constant_bound([-bound])
    return Build(
        f"upright {spec.frame}", lambda name: IntervalConstraint(name, make(), ["angle"], ["rad"], n, lo, hi)
    )
