"""Terms: the objective and constraint pieces of a compiled task.

Every term has two phases, as in cvxpy's DPP discipline: ``build(dq)`` runs once when the
task is compiled and declares the term's Parameters; ``update(state)`` runs every control
step and only sets their values. Constraint terms also check a candidate ``dq`` in numpy,
independently of the solver, and can build an elastic (slack) copy of themselves for
diagnosing infeasible steps.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.revision import Revision, Sealed
from ccmc.terms.state import StepState


@dataclass(frozen=True)
class Violation:
    """A hard-constraint row a dq does not satisfy: by how much, in the row's units."""

    row: str
    amount: float
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.row}: {self.detail or f'off by {self.amount:.3g}'}"


class Term(Sealed, ABC):
    """A piece of the per-step problem; ``name`` identifies it in results and messages.

    A compiled task seals its terms: what their rows are made of is then fixed, and what may
    change at run time (weights, bounds, a port) is a validated attribute or setter that bumps
    the task's ``revision`` (see :mod:`ccmc.revision`).
    """

    FIXED = frozenset(
        {"name", "rows", "frame", "dofs", "n", "m", "row_map", "row_names", "units", "unit", "H", "h", "C",
         "factor", "index", "bands", "scale", "margin", "port_rows", "revision"}
    )  # fmt: skip
    REBUILD = "compile the task anew (ccmc.Controller)"
    name: str
    revision: Revision | None = None

    @abstractmethod
    def update(self, state: StepState) -> None:
        """Set this term's Parameter values for the step (no cvxpy objects are created)."""

    def parameters(self) -> list[cp.Parameter]:
        """The term's cvxpy Parameters: the per-step data its ``update`` sets."""
        return [v for v in vars(self).values() if isinstance(v, cp.Parameter)]


class ObjectiveTerm(Term):
    """A cost ``||W (J dq - target)||^2`` (minimizing the square is minimizing the norm)."""

    @abstractmethod
    def build(self, dq: cp.Variable) -> cp.Expression:
        """The term's cost expression, built once."""

    @abstractmethod
    def residual(self, dq: Array) -> float:
        """Weighted residual norm ``||W (J dq - target)||`` at the current step."""


class ConstraintTerm(Term):
    """A hard constraint, linearized at the step: it holds or the robot does not move."""

    @abstractmethod
    def build(self, dq: cp.Variable) -> list[cp.Constraint]:
        """The term's constraints, built once."""

    @abstractmethod
    def build_elastic(self, dq: cp.Variable) -> tuple[list[cp.Constraint], cp.Variable, list[str]]:
        """Constraints with a non-negative slack per row; returns (constraints, slack, row names)."""

    @abstractmethod
    def violations(self, dq: Array, tol: float) -> list[Violation]:
        """Rows that ``dq`` violates by more than ``tol`` (in numpy, from this step's data)."""

    @abstractmethod
    def active(self, dq: Array, tol: float) -> list[str]:
        """Names of the rows that are active (within ``tol`` of their bound) at ``dq``."""

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        """Human text for row ``index`` needing ``slack`` more room (for infeasibility reports)."""
        return f"needs {slack:.4g} more"

    frame: str = "joints"
    """Task frame of the constraint; joint-space constraints are linear in dq, hence exact."""

    def nonlinear_violation(self, displacement: Array) -> float:
        """How far the *actual* displacement of ``frame`` (FK after q + dq, 6-vector in the
        frame's coordinates at q) violates the constraint; 0 when it holds. Joint-space
        constraints are exact, so the base version returns 0."""
        return 0.0


class RowsConstraint(ConstraintTerm):
    """A constraint of one-sided linear rows ``G dq <= h`` with named rows.

    Subclasses set ``self.G`` / ``self.h`` values in ``update`` (arrays of shape (m, n), (m,)),
    and name each row in ``self.row_names``.
    """

    row_names: list[str]
    units: list[str]

    def __init__(self, name: str, n: int, m: int, constant_G: Array | None = None) -> None:
        self.name = name
        self.n = n
        self.m = m
        self.G_value = np.zeros((m, n)) if constant_G is None else constant_G
        self.h_value = np.zeros(m)
        self._G: cp.Parameter | Array = (
            cp.Parameter((m, n), name=f"{_safe(name)}_G") if constant_G is None else constant_G
        )
        self._h = cp.Parameter(m, name=f"{_safe(name)}_h")

    def set_rows(self, G: Array | None, h: Array) -> None:
        if G is not None:
            self.G_value = G
            assert isinstance(self._G, cp.Parameter)
            self._G.save_value(G)  # save_value: the .value setter's checks cost ~80 us a call
        self.h_value = h
        self._h.save_value(h)

    def build(self, dq: cp.Variable) -> list[cp.Constraint]:
        return [self._G @ dq <= self._h]

    def build_elastic(self, dq: cp.Variable) -> tuple[list[cp.Constraint], cp.Variable, list[str]]:
        s = cp.Variable(self.m, nonneg=True, name=f"{_safe(self.name)}_slack")
        return [self._G @ dq <= self._h + s], s, list(self.row_names)

    def slack(self, dq: Array) -> Array:
        return self.h_value - self.G_value @ dq

    def _slack_of(self, dq: Array) -> Array:
        # violations() then active() on the same dq and rows (the controller's order): one product
        c = self._slack_cache
        if c[0] is dq and c[1] is self.G_value and c[2] is self.h_value:
            return c[3]
        s = self.h_value - self.G_value @ dq
        self._slack_cache = (dq, self.G_value, self.h_value, s)
        return s

    _slack_cache: tuple[Array | None, Array | None, Array | None, Array] = (None, None, None, np.zeros(0))

    def violations(self, dq: Array, tol: float) -> list[Violation]:
        s = self._slack_of(dq)
        if s.min() >= -tol:
            return []
        bad = np.flatnonzero(s < -tol)
        return [Violation(self.row_names[i], float(-s[i]), self.describe_slack(int(i), float(-s[i]), dq)) for i in bad]

    def active(self, dq: Array, tol: float) -> list[str]:
        s = self._slack_of(dq)
        return [self.row_names[i] for i in np.abs(s).__le__(tol).nonzero()[0]]

    row_map: Array | None = None
    """For a Cartesian constraint: (m, k) rows on the selected DOF's displacement, G = row_map J_S."""
    dofs: Array | None = None

    def nonlinear_violation(self, displacement: Array) -> float:
        if self.row_map is None or self.dofs is None:
            return 0.0
        over = self.row_map @ displacement[self.dofs] - self.h_value
        return max(0.0, float(over.max()))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)
