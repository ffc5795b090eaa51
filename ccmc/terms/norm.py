"""Euclidean bound on a frame's error over some DOF (eq. 3), an exact second-order cone."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched
from ccmc.terms.base import ConstraintTerm, Violation, _safe
from ccmc.terms.frame import Bound, BoundFn, FrameRows, checked_bound
from ccmc.terms.state import StepState


class NormConstraint(ConstraintTerm):
    """``||J_S dq - target_S||_2 <= eps``, solved as a cone by Clarabel (no polygon)."""

    # assigning it is checked and bumps the task's revision (the fast path lays it out again)
    bound = Watched()

    def _check_bound(self, fn: object) -> BoundFn:
        out = checked_bound(fn, 1, f"the bound of '{self.name}'")
        if out is None:
            raise InputError(f"norm constraint '{self.name}' needs a bound")
        if isinstance(out, Bound) and (out.constant[0] < 0 or out.factor[0] < 0):
            raise InputError(f"the bound of '{self.name}' must be >= 0, got {out!r}")
        return out

    def __init__(self, name: str, rows: FrameRows, n: int, bound: BoundFn, unit: str) -> None:
        self.name = name
        self.rows = rows
        self.bound = bound
        self.unit = unit
        self.frame = rows.frame
        k = len(rows.dofs)
        self._J = cp.Parameter((k, n), name=f"{_safe(name)}_J")
        self._t = cp.Parameter(k, name=f"{_safe(name)}_t")
        self._eps = cp.Parameter(nonneg=True, name=f"{_safe(name)}_eps")
        self.J_value = np.zeros((k, n))
        self.t_value = np.zeros(k)
        self.eps_value = 0.0

    def build(self, dq: cp.Variable) -> list[cp.Constraint]:
        return [cp.norm(self._J @ dq - self._t, 2) <= self._eps]

    def build_elastic(self, dq: cp.Variable) -> tuple[list[cp.Constraint], cp.Variable, list[str]]:
        s = cp.Variable(1, nonneg=True, name=f"{_safe(self.name)}_slack")
        return [cp.norm(self._J @ dq - self._t, 2) <= self._eps + s[0]], s, [self.name]

    def update(self, state: StepState) -> None:
        self.J_value = self.rows.jacobian(state)
        self.t_value = self.rows.target(state)
        self.eps_value = float(self.bound(state)[0])
        if not self.eps_value >= 0.0:
            raise ValueError(f"norm constraint '{self.name}': bound must be >= 0, got {self.eps_value}")
        # save_value: the .value setter's checks cost ~80 us a call; shapes are fixed at build
        self._J.save_value(self.J_value)
        self._t.save_value(self.t_value)
        self._eps.save_value(self.eps_value)

    def norm(self, dq: Array) -> float:
        return float(np.linalg.norm(self.J_value @ dq - self.t_value))

    def nonlinear_violation(self, displacement: Array) -> float:
        actual = float(np.linalg.norm(displacement[self.rows.dofs] - self.t_value))
        return max(0.0, actual - self.eps_value)

    def violations(self, dq: Array, tol: float) -> list[Violation]:
        over = self.norm(dq) - self.eps_value
        if over > tol:
            return [Violation(self.name, over, self.describe_slack(0, over, dq))]
        return []

    def active(self, dq: Array, tol: float) -> list[str]:
        return [self.name] if abs(self.norm(dq) - self.eps_value) <= tol else []

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        return f"needs |error| {self.norm(dq):.4g} {self.unit}, bound {self.eps_value:.4g} {self.unit}"
