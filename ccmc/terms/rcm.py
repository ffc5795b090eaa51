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

The rows handed to the solver are scaled by ``s = 1 / (largest row norm of A)``: A's entries
are lever arms of ~100s of mm, and rows of unit norm keep the problem data well scaled for
interior-point solvers at ccmc's tight tolerances. Checks, tolerances and messages stay in mm.
"""

from __future__ import annotations

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array, rotation_from_vector
from ccmc.revision import Revision
from ccmc.terms.base import Violation
from ccmc.terms.frame import BoundFn, FrameRows, checked_bound
from ccmc.terms.norm import NormConstraint
from ccmc.terms.polygon import PolygonConstraint
from ccmc.terms.state import StepState
from ccmc.values import frozen, real_vector

DEFAULT_MARGIN = 0.05
"""Default margin as a fraction of eps: the linearization error of a step of ~1 mm / 0.01 rad
with the port ~200 mm from the frame origin is ~0.01 mm (measured in docs/section6.md)."""


def port_offset(T_base_frame: Array, port_base: Array) -> Array:
    """Lateral offset (2,) of the port from the shaft (the frame's z-axis), in the frame's x, y (mm)."""
    R = T_base_frame[:3, :3]
    return R.T[:2] @ (np.asarray(port_base, dtype=float) - T_base_frame[:3, 3])


def port_distance(T_base_frame: Array, port_base: Array) -> float:
    """Distance (mm) between the port point and the shaft axis: the nonlinear check of the constraint."""
    return float(np.linalg.norm(port_offset(T_base_frame, port_base)))


class PortRows(FrameRows):
    """The two rows ``A dq`` with target ``c_xy``: their error is minus the offset after the step."""

    frame_dofs = False
    """The rows are not DOF of the frame (``dofs`` only sizes them): the controller's rank check
    of constrained frame DOF skips them. A may lose rank harmlessly, e.g. A = 0 on plrcm-distal,
    whose mechanism keeps the shaft through its RCM whatever the distal joints do."""

    def __init__(self, frame: str, port_base: Array, n: int) -> None:
        super().__init__(frame, np.array([0, 1], dtype=np.intp), "zero", None, 2)
        self.revision: Revision | None = None
        """The owning task's revision, bumped when the port moves (set by the term)."""
        self.port = frozen(np.zeros(3))
        self.set_port(port_base)
        self._A = np.zeros((2, n))
        self._c = np.zeros(3)
        self.scale = 1.0
        """This step's row scale s (1/mm): the solver sees ``s A`` and ``s c_xy``."""
        self._sA = np.zeros((2, n))
        self._sc = np.zeros(2)
        self._state: StepState | None = None

    def set_port(self, port_base: Array) -> None:
        """Move the port (base coordinates, mm); used from the next update on, no rebuild."""
        self.port = frozen(real_vector(port_base, 3, "the port", detail=" [x, y, z] (mm, base coordinates)"))
        self._state = None
        if self.revision is not None:
            self.revision.bump()

    def _refresh(self, state: StepState) -> None:
        if state is self._state:
            return
        self._state = state
        T = state.poses[self.frame]
        J = state.jacobians[self.frame]
        c = T[:3, :3].T @ (self.port - T[:3, 3])
        self._c = c
        cx, cy, cz = c
        M = np.array([[0.0, cz, -cy], [-cz, 0.0, cx]])
        self._A = J[:2] + M @ J[3:]
        largest = float(np.sqrt(np.max(np.einsum("ij,ij->i", self._A, self._A))))
        self.scale = 1.0 / largest if largest > 1e-9 else 1.0
        self._sA = self.scale * self._A
        self._sc = self.scale * c[:2]

    def jacobian(self, state: StepState) -> Array:
        """``s A`` (2, n): this step's scaled rows."""
        self._refresh(state)
        return self._sA

    def target(self, state: StepState) -> Array:
        """``s c_xy`` (2,): this step's scaled port offset."""
        self._refresh(state)
        return self._sc

    def offset_after(self, dq: Array) -> Array:
        """The linearized lateral offset after the step, ``c_xy - A dq`` (mm)."""
        return self._c[:2] - self._A @ dq

    @property
    def distance(self) -> float:
        """Distance of the port from the shaft at the last update (mm)."""
        return float(np.hypot(self._c[0], self._c[1]))

    def distance_after(self, displacement: Array) -> float:
        """Port-to-shaft distance (mm) after the frame moves by ``displacement`` (6, its own axes)."""
        R = rotation_from_vector(displacement[3:])
        c = R.T[:2] @ (self._c - displacement[:3])
        return float(np.hypot(c[0], c[1]))


class _PortTerm:
    """What the cone and polygon forms share: the port, eps with its margin, the row scale."""

    port_rows: PortRows
    bound: BoundFn
    revision: Revision | None

    def _init_port(self, rows: PortRows, eps: BoundFn, margin: float | None) -> None:
        self.port_rows = rows
        self.margin = margin
        """Absolute margin (mm), or None for DEFAULT_MARGIN x eps."""
        self.set_bound(eps)

    def set_bound(self, eps: BoundFn) -> None:
        """New eps (mm, as a bound function); the margin is taken off it."""
        checked = checked_bound(eps, 1, f"the bound of '{self.name}'")  # type: ignore[attr-defined]
        if checked is None:
            raise InputError("an rcm constraint needs a bound")
        eps = checked
        self.eps = eps
        self.eps_full = 0.0
        """This step's eps before the margin (mm)."""
        margin = self.margin

        def scaled(state: StepState) -> Array:
            e = eps(state)
            self.eps_full = float(e[0])
            self.eps_linear = float(e[0]) * (1.0 - DEFAULT_MARGIN) if margin is None else float(e[0]) - margin
            self.port_rows._refresh(state)
            return np.full(len(e), self.eps_linear * self.port_rows.scale)

        self.eps_linear = 0.0
        """This step's bound on the linearized offset, eps - margin (mm)."""
        self.bound = scaled

    def _over(self, dq: Array) -> str:
        d = float(np.linalg.norm(self.port_rows.offset_after(dq)))
        return f"needs the shaft {d:.4g} mm from the port, bound {self.eps_linear:.4g} mm (eps - margin)"

    def nonlinear_violation(self, displacement: Array) -> float:
        """How far the shaft ends up outside eps of the port after the actual motion (mm)."""
        return max(0.0, self.port_rows.distance_after(displacement) - self.eps_full)

    def set_port(self, port_base: Array) -> None:
        """Move the port (base coordinates, mm): the time-varying fulcrum; no rebuild."""
        self.port_rows.revision = self.revision
        self.port_rows.set_port(port_base)

    @property
    def port(self) -> Array:
        """The port (base coordinates, mm), a copy."""
        return self.port_rows.port.copy()


class RcmCone(_PortTerm, NormConstraint):
    """``||c_xy - A dq||_2 <= eps - margin``: the exact second-order cone form."""

    def __init__(self, name: str, rows: PortRows, n: int, eps: BoundFn, margin: float | None) -> None:
        NormConstraint.__init__(self, name, rows, n, eps, "mm")
        self._init_port(rows, eps, margin)

    def violations(self, dq: Array, tol: float) -> list[Violation]:
        """Checked in mm: the offset after the step against eps - margin, to ``tol`` mm."""
        s = self.port_rows.scale
        return [Violation(v.row, v.amount / s, v.detail) for v in NormConstraint.violations(self, dq, tol * s)]

    def active(self, dq: Array, tol: float) -> list[str]:
        return NormConstraint.active(self, dq, tol * self.port_rows.scale)

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        return self._over(dq)


class RcmPolygon(_PortTerm, PolygonConstraint):
    """``C (A dq - c_xy) <= eps'``: ``sides`` half-planes (eq. 4) around or inside the cone."""

    def __init__(
        self, name: str, rows: PortRows, n: int, eps: BoundFn, margin: float | None, sides: int, fit: str
    ) -> None:
        PolygonConstraint.__init__(self, name, rows, n, eps, sides, fit, "mm")
        self._init_port(rows, eps, margin)

    def violations(self, dq: Array, tol: float) -> list[Violation]:
        """Checked in mm: each side against eps' (after margin and fit), to ``tol`` mm."""
        s = self.port_rows.scale
        return [Violation(v.row, v.amount / s, v.detail) for v in PolygonConstraint.violations(self, dq, tol * s)]

    def active(self, dq: Array, tol: float) -> list[str]:
        return PolygonConstraint.active(self, dq, tol * self.port_rows.scale)

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        return self._over(dq)
