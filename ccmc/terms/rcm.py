"""A remote centre of motion (or fulcrum): the instrument shaft keeps passing through a port.

The shaft is the z-axis of an instrument frame {s} (pose ``[R | p]`` in base coordinates).
The port point c, expressed in {s}, is ``c_s = R^T (c - p)``; its x-y part is the port's
lateral offset from the shaft (its length: the distance between port and shaft axis). After
a small body displacement ``[v; w] = J_s dq`` of {s}, ``c_s`` becomes ``c_s - v - w x c_s``,
so the lateral offset after the step is, to first order,

    ``o(dq) = c_xy - A dq``,  ``A = J_v[x, y] + [[0, c_z, -c_y], [-c_z, 0, c_x]] J_w``,

and the constraint is ``||o(dq)|| <= eps`` (mm): an exact second-order cone, or the
polygon of eq. (4) for QP-only backends. The port is per-step data
(:meth:`PortRows.set_port`): a moving port (breathing, a shifting body wall: the
time-varying fulcrum of HISAR) is followed without rebuilding the problem. The bound applied
to the linearization is ``eps - margin``, so that the nonlinear offset after a step stays
within eps.

The rows are :class:`PortRows`, written each step; :class:`RcmConstraint` holds them to the
cone or to the polygon's sides, and checks the actual motion (FK) against eps itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError
from ccmc.jit import njit
from ccmc.kinematics.transforms import Array, rotation_from_vector
from ccmc.limits import MAX_VALUE
from ccmc.revision import Watched
from ccmc.spec.task import RcmSpec
from ccmc.terms.base import BoundSlot, Constraint, Term
from ccmc.terms.bound import Bound, constant_bound
from ccmc.terms.polygon import polygon
from ccmc.terms.registry import Build, PathKey, builds, task_check
from ccmc.terms.rows import Block, StepRows, block
from ccmc.values import frozen, real_vector

if TYPE_CHECKING:
    from ccmc.problem import StepView
    from ccmc.resolve import Resolver

DEFAULT_MARGIN = 0.05
"""Default margin as a fraction of eps: the linearization error of a step of ~1 mm / 0.01 rad
with the port ~200 mm from the frame origin is ~0.01 mm (measured in docs/section6.md)."""


@njit(cache=True)
def _port_rows(T, Jf, port, J, t):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The port in the frame's axes, ``c = R^T (port - p)``, and the rows
    ``A = J_v[x, y] + [[0, c_z, -c_y], [-c_z, 0, c_x]] J_w`` into ``J``, ``c_xy`` into ``t``."""
    c = np.empty(3)
    for i in range(3):
        acc = 0.0
        for k in range(3):
            acc += T[k, i] * (port[k] - T[k, 3])
        c[i] = acc
    for j in range(Jf.shape[1]):
        J[0, j] = Jf[0, j] + c[2] * Jf[4, j] - c[1] * Jf[5, j]
        J[1, j] = Jf[1, j] - c[2] * Jf[3, j] + c[0] * Jf[5, j]
    t[0] = c[0]
    t[1] = c[1]
    return c


def port_offset(T_base_frame: Array, port_base: Array) -> Array:
    """Lateral offset (2,) of the port from the shaft (the frame's z-axis), in the frame's x, y (mm)."""
    R = T_base_frame[:3, :3]
    return R.T[:2] @ (np.asarray(port_base, dtype=float) - T_base_frame[:3, 3])


def port_distance(T_base_frame: Array, port_base: Array) -> float:
    """Distance (mm) between the port point and the shaft axis: the nonlinear check of the constraint."""
    return float(np.linalg.norm(port_offset(T_base_frame, port_base)))


class PortRows(StepRows):
    """The two rows ``A dq`` with target ``c_xy``: their error is minus the offset after the step.

    ``A`` may lose rank harmlessly (A = 0 on plrcm-distal, whose mechanism keeps the shaft
    through its RCM whatever the distal joints do): the rows are not DOF of the frame, so the
    controller's rank test skips them.
    """

    FIXED = frozenset({"frame", "size"})

    def __init__(self, frame: str, port_base: Array) -> None:
        self.frame = frame
        self.size = 2
        self.port = frozen(np.zeros(3))
        self.set_port(port_base)
        self._now = _PortNow()
        self.seal()

    def set_port(self, port_base: Array) -> None:
        """Move the port (base coordinates, mm); used from the next step on, no rebuild."""
        self.port = frozen(real_vector(port_base, 3, "the port", detail=" [x, y, z] (mm, base coordinates)"))

    def write(self, step: StepView, J: Array, t: Array) -> None:
        now = self._now
        now.c = _port_rows(step.pose(self.frame), step.jacobian(self.frame), self.port, J, t)
        now.A = J  # this step's rows (a view; the next write replaces them)

    def actual_error(self, displacement: Array) -> Array:
        """Minus the port's lateral offset from the shaft after the frame's actual motion (mm)."""
        R = rotation_from_vector(displacement[3:])
        return -(self._now.c - displacement[:3]).dot(R[:, :2])

    def offset_after(self, dq: Array) -> Array:
        """The linearized lateral offset after the step, ``c_xy - A dq`` (mm)."""
        return self._now.c[:2] - self._now.A @ dq

    @property
    def distance(self) -> float:
        """Distance of the port from the shaft at the last step (mm)."""
        return float(np.hypot(self._now.c[0], self._now.c[1]))


class _PortNow:
    """This step's port in the frame's axes (``c``, mm) and rows (``A``): per-step values of a
    sealed source, written without checks."""

    __slots__ = ("A", "c")

    def __init__(self) -> None:
        self.c: Array = np.zeros(3)
        self.A: Array = np.zeros((2, 0))


class RcmConstraint(Constraint):
    """The shaft within eps of the port after the step: ``||c_xy - A dq|| <= eps - margin`` as
    an exact second-order cone (``form='cone'``) or ``sides`` half-planes of eq. (4)
    (``form='polygon'``, ``fit`` outer or inner); the actual motion (FK) is checked against
    eps. The port is per-step data (:meth:`set_port`), eps may change (:meth:`set_bound`)."""

    bound = Watched()
    """eps (mm), a constant :class:`~ccmc.terms.bound.Bound` of one entry."""
    rows: PortRows

    def __init__(
        self,
        name: str,
        rows: PortRows,
        n: int,
        eps: Bound,
        margin: float | None,
        form: str = "cone",
        sides: int = 8,
        fit: str = "inner",
    ) -> None:
        self.name = name
        self.rows = rows
        self.n = n
        self.margin = margin
        """Absolute margin (mm), or None for DEFAULT_MARGIN x eps."""
        self.form = form
        self.sides = sides
        self.factor = 1.0 if fit == "outer" else float(np.cos(np.pi / sides))
        self.unit = "mm"
        self.bound = eps

    def _check_bound(self, eps: object) -> Bound:
        if not isinstance(eps, Bound) or eps.constant.shape != (1,) or np.any(eps.factor != 0.0):
            raise InputError(f"the bound of '{self.name}' is a length: constant_bound([eps]) (mm), got {eps!r:.80}")
        margin = DEFAULT_MARGIN * float(eps.constant[0]) if self.margin is None else self.margin
        if not float(eps.constant[0]) > margin:
            raise InputError(f"the bound of '{self.name}' must be above its margin ({margin:g} mm), got {eps!r}")
        return eps

    def bound_slot(self) -> BoundSlot:
        return BoundSlot(1, ("mm",), relative=False, strict=True)

    def apply_bound(self, bound: Any) -> None:
        self.bound = bound

    def saved_bounds(self) -> Any:
        return self.bound

    def restore_bounds(self, saved: Any) -> None:
        self.bound = saved

    def set_bound(self, eps: Bound) -> None:
        """New eps (mm); the margin is taken off it for the linearized rows."""
        self.bound = eps

    @property
    def eps(self) -> float:
        """eps (mm): the bound on the actual port-to-shaft distance."""
        return float(self.bound.constant[0])

    @property
    def eps_linear(self) -> float:
        """eps - margin (mm): the bound on the linearized offset."""
        return self.eps - (DEFAULT_MARGIN * self.eps if self.margin is None else self.margin)

    def set_port(self, port_base: Array) -> None:
        """Move the port (base coordinates, mm): the time-varying fulcrum; no rebuild."""
        self.rows.set_port(port_base)

    @property
    def port(self) -> Array:
        """The port (base coordinates, mm)."""
        return self.rows.port

    @property
    def port_rows(self) -> PortRows:
        return self.rows

    def block(self, limits: tuple[Array, Array]) -> Block:
        if self.form == "cone":
            return block("cone", self.rows, np.eye(2), [self.name], ["mm"], [self.eps_linear], check=[self.eps])
        s = self.sides
        names = [f"{self.name} side {k + 1}" for k in range(s)]
        return block("inequality", self.rows, polygon(s), names, ["mm"] * s, np.full(s, self.factor * self.eps_linear),
                     check=np.full(s, self.eps))  # fmt: skip

    def actual_violation(self, error: Array) -> float:
        """How far the shaft ends up outside eps of the port after the actual motion (mm)."""
        return max(0.0, float(np.hypot(error[0], error[1])) - self.eps)

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        d = float(np.linalg.norm(self.rows.offset_after(dq)))
        return f"needs the shaft {d:.4g} mm from the port, bound {self.eps_linear:.4g} mm (eps - margin)"


def port_position(res: Resolver, port: str | list[float], path: PathKey) -> Array | None:
    """The port point (base coordinates, mm): a base-fixed robot frame's origin, or the numbers."""
    if isinstance(port, list):
        if any(abs(x) > MAX_VALUE for x in port):
            res.error(path, f"a port's coordinates are at most {MAX_VALUE:g} mm in magnitude (ccmc.limits.MAX_VALUE)")
            return None
        return np.asarray(port, dtype=float)
    robot = res.robot
    if not res.frame(port, path):
        return None
    mount = robot.chain.mounts.get(port)
    if mount is None or mount.segment >= 0:
        res.error(path, f"the port frame '{port}' moves with the robot; use a frame with 'after: base' or [x, y, z]")
        return None
    return np.array(robot.fk(robot.home, port)[:3, 3])


def shared_port_rows(res: Resolver, frame: str, port_base: Array, role: str) -> Callable[[], PortRows]:
    """A maker of the :class:`PortRows` of ``frame`` and ``port_base`` for a term of ``role``
    ('constraint' or 'objective'): in one compiled task the first rcm constraint and the first
    rcm objective on the same frame and port share their rows (each step writes them once, and
    :meth:`PortRows.set_port` moves the port of both); any other term gets rows of its own."""
    key = f"rcm-port:{frame}:{np.asarray(port_base, dtype=float).tolist()}"

    def make() -> PortRows:
        rows, taken = res.shared.get(key, (None, set()))
        if rows is not None and role not in taken:
            taken.add(role)
            return rows
        made = PortRows(frame, port_base)
        if rows is None:
            res.shared[key] = (made, {role})
        return made

    return make


@builds(RcmSpec)
def build_rcm(res: Resolver, spec: RcmSpec, path: PathKey) -> Build | None:
    """``{kind: rcm, frame, port, bound, margin, form, sides, fit}``: the shaft through the port."""
    frame_ok = res.frame(spec.frame, (*path, "frame"), cartesian="rcm")
    port = port_position(res, spec.port, (*path, "port"))
    eps = res.number(spec.bound, "mm", (*path, "bound"))
    margin = None if spec.margin is None else res.number(spec.margin, "mm", (*path, "margin"))
    if eps is not None and eps <= 0:
        res.error((*path, "bound"), f"bound must be > 0 mm, got {eps}")
        return None
    if eps is not None and margin is not None and not 0 <= margin < eps:
        res.error((*path, "margin"), f"margin must be in [0, bound) = [0, {eps:g}) mm, got {margin:g}")
        return None
    if not frame_ok or port is None or eps is None or (spec.margin is not None and margin is None):
        return None
    n, rows = res.robot.n, shared_port_rows(res, spec.frame, port, "constraint")
    bound = constant_bound([eps])
    form, sides, fit = spec.form, spec.sides, spec.fit
    return Build(f"rcm {spec.frame}", lambda name: RcmConstraint(name, rows(), n, bound, margin, form, sides, fit))


@task_check
def check_passive(res: Resolver, terms: list[Term]) -> None:
    """Passive joints are unknowns of the QP: an ``rcm`` (fulcrum) constraint must tie them.

    Refuses the task when the robot has passive joints and no rcm constraint, or when a
    passive joint does not move any rcm constraint's frame (checked at the robot's home).
    """
    robot = res.robot
    if not robot.passive.any():
        return
    names = [robot.joint_names[i] for i in np.flatnonzero(robot.passive)]
    ports = [t for t in terms if isinstance(t, RcmConstraint)]
    if not ports:
        res.error(
            ("constraints",),
            f"robot '{robot.name}' has passive joints ({', '.join(names)}) that only a fulcrum determines; "
            "add {kind: rcm, frame: <instrument frame>, port: <port frame or [x, y, z]>, bound: <mm>}",
        )
        return
    moved = np.zeros(robot.n, dtype=bool)
    for t in ports:
        moved |= np.any(robot.jacobian(robot.home, t.rows.frame) != 0.0, axis=0)
    free = [robot.joint_names[i] for i in np.flatnonzero(robot.passive & ~moved)]
    if free:
        res.error(
            ("constraints",),
            f"passive joints {', '.join(free)} do not move the frame of any rcm constraint, so nothing "
            "determines them; constrain a frame after them (e.g. the instrument's)",
        )
