"""The compiler's resolution of the Section VI kinds: ``upright`` and ``rcm`` (docs/section6.md).

Each function checks a spec against the robot (errors go to the compiler's resolver, with
their place in the task file) and returns a factory that builds the term once its unique
name is known, or None when the spec is invalid. :func:`check_passive` refuses a task that
leaves a robot's passive joints undetermined.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.spec.quantity import parse_quantity
from ccmc.spec.task import IMPORTANCE, RcmSpec, UprightObjectiveSpec, UprightSpec
from ccmc.terms import ConstraintTerm, FrameObjective
from ccmc.terms.frame import constant_bound
from ccmc.terms.rcm import PortRows, RcmCone, RcmPolygon
from ccmc.terms.upright import UprightConstraint, UprightRows

if TYPE_CHECKING:
    from ccmc.compiler import _Resolver

PathKey = tuple[str | int, ...]


def _cartesian_frame(res: _Resolver, frame: str, path: PathKey, kind: str) -> bool:
    if frame == "joints":
        res.error(path, f"a {kind} term needs a Cartesian frame, not joints")
        return False
    return res.frame(frame, path)


def _quantity(res: _Resolver, value: float | str, kind: str, path: PathKey) -> float | None:
    try:
        return parse_quantity(value, kind)
    except ValueError as exc:
        res.error(path, str(exc))
        return None


def _upright_rows(
    res: _Resolver, spec: UprightObjectiveSpec | UprightSpec, path: PathKey
) -> Callable[[], UprightRows] | None:
    if not _cartesian_frame(res, spec.frame, (*path, "frame"), "upright"):
        return None
    follow = spec.angle == "command"
    angle = 0.0 if follow else _quantity(res, spec.angle, "angle", (*path, "angle"))
    if angle is None:
        return None
    up = np.asarray(spec.up, dtype=float)
    n = res.robot.n
    return lambda: UprightRows(spec.frame, up, angle, n, follow_command=follow)


def upright_objective(
    res: _Resolver, spec: UprightObjectiveSpec, path: PathKey
) -> Callable[[str], FrameObjective] | None:
    """``w (phi + dphi - angle)`` as a one-row least-squares objective (rad, scale 1)."""
    rows = _upright_rows(res, spec, path)
    raw: list[Any] = spec.weights if isinstance(spec.weights, list) else [spec.weights]
    if len(raw) != 1:
        res.error((*path, "weights"), f"the upright angle is one DOF: give one weight, got {len(raw)}")
        return None
    w = IMPORTANCE[raw[0]] if isinstance(raw[0], str) else float(raw[0])
    if not (np.isfinite(w) and w >= 0):
        res.error((*path, "weights"), "weights must be finite and >= 0")
        return None
    if rows is None:
        return None
    make_rows = rows
    n = res.robot.n
    return lambda name: FrameObjective(name, make_rows(), np.array([w]), n, np.ones(1))


def upright_constraint(res: _Resolver, spec: UprightSpec, path: PathKey) -> Callable[[str], ConstraintTerm] | None:
    """``|phi + dphi - angle| <= bound`` as two interval rows (rad)."""
    rows = _upright_rows(res, spec, path)
    bound = _quantity(res, spec.bound, "angle", (*path, "bound"))
    if bound is not None and bound < 0:
        res.error((*path, "bound"), f"bound must be >= 0, got {bound}")
        return None
    if rows is None or bound is None:
        return None
    make_rows = rows
    hi = constant_bound(np.array([bound]))
    lo = constant_bound(np.array([-bound]))
    n = res.robot.n
    return lambda name: UprightConstraint(name, make_rows(), n, lo, hi)


def port_position(res: _Resolver, port: str | list[float], path: PathKey) -> Array | None:
    """The port point (base coordinates, mm): a base-fixed robot frame's origin, or the numbers."""
    if isinstance(port, list):
        return np.asarray(port, dtype=float)
    robot = res.robot
    if not res.frame(port, path):
        return None
    mount = robot.chain.mounts.get(port)
    if mount is None or mount.segment >= 0:
        res.error(path, f"the port frame '{port}' moves with the robot; use a frame with 'after: base' or [x, y, z]")
        return None
    return np.array(robot.fk(robot.home, port)[:3, 3])


def rcm_constraint(res: _Resolver, spec: RcmSpec, path: PathKey) -> Callable[[str], ConstraintTerm] | None:
    """The shaft within eps of the port after the step: a cone, or a polygon of ``sides``."""
    frame_ok = _cartesian_frame(res, spec.frame, (*path, "frame"), "rcm")
    port = port_position(res, spec.port, (*path, "port"))
    eps = _quantity(res, spec.bound, "length", (*path, "bound"))
    margin = None if spec.margin is None else _quantity(res, spec.margin, "length", (*path, "margin"))
    if eps is not None and eps <= 0:
        res.error((*path, "bound"), f"bound must be > 0 mm, got {eps}")
        return None
    if eps is not None and margin is not None and not 0 <= margin < eps:
        res.error((*path, "margin"), f"margin must be in [0, bound) = [0, {eps:g}) mm, got {margin:g}")
        return None
    if not frame_ok or port is None or eps is None or (spec.margin is not None and margin is None):
        return None
    n = res.robot.n
    fn = constant_bound(np.array([eps]))
    frame, sides, fit = spec.frame, spec.sides, spec.fit
    if spec.form == "cone":
        return lambda name: RcmCone(name, PortRows(frame, port, n), n, fn, margin)
    return lambda name: RcmPolygon(name, PortRows(frame, port, n), n, fn, margin, sides, fit)


def constraint(res: _Resolver, spec: UprightSpec | RcmSpec, path: PathKey) -> Callable[[str], ConstraintTerm] | None:
    """Factory of the term of an ``upright`` or ``rcm`` constraint spec (None if invalid)."""
    if isinstance(spec, UprightSpec):
        return upright_constraint(res, spec, path)
    return rcm_constraint(res, spec, path)


def check_passive(res: _Resolver, constraints: list[ConstraintTerm]) -> None:
    """Passive joints are unknowns of the QP: an ``rcm`` (fulcrum) constraint must tie them.

    Refuses the task when the robot has passive joints and no rcm constraint, or when a
    passive joint does not move any rcm constraint's frame (checked at the robot's home).
    """
    robot = res.robot
    if not robot.passive.any():
        return
    names = [robot.joint_names[i] for i in np.flatnonzero(robot.passive)]
    ports = [c for c in constraints if isinstance(c, RcmCone | RcmPolygon)]
    if not ports:
        res.error(
            ("constraints",),
            f"robot '{robot.name}' has passive joints ({', '.join(names)}) that only a fulcrum determines; "
            "add {kind: rcm, frame: <instrument frame>, port: <port frame or [x, y, z]>, bound: <mm>}",
        )
        return
    moved = np.zeros(robot.n, dtype=bool)
    for c in ports:
        moved |= np.any(robot.jacobian(robot.home, c.port_rows.frame) != 0.0, axis=0)
    free = [robot.joint_names[i] for i in np.flatnonzero(robot.passive & ~moved)]
    if free:
        res.error(
            ("constraints",),
            f"passive joints {', '.join(free)} do not move the frame of any rcm constraint, so nothing "
            "determines them; constrain a frame after them (e.g. the instrument's)",
        )
