"""The fast conic backend: a persistent Clarabel solver fed from cvxpy's parameter-to-data map.

cvxpy compiles the task once (the problem structure stays cvxpy's); every step this backend
evaluates the map in numpy (:class:`~ccmc.backends.canonical.CanonicalMap`), writes the new
values into the same Clarabel solver in place (``DefaultSolver.update``, same sparsity) and
solves. Same canonical data and tolerances as the reference backend, without its per-step
Python overhead. Handles every task ccmc compiles (QPs and second-order cones).
"""

from __future__ import annotations

from typing import Any

import clarabel
import numpy as np

from ccmc.backends.base import CLARABEL_SETTINGS, Backend, SolveOutcome
from ccmc.backends.canonical import CanonicalMap
from ccmc.compiler import CompiledTask
from ccmc.errors import InputError

FAST_SETTINGS: dict[str, bool] = {"iterative_refinement_enable": False}
"""Opt-in, ``Controller(robot, task, backend="clarabel", **FAST_SETTINGS)``: no iterative
refinement of the KKT solves, about 40% of Clarabel's time on Table I's problems. dq stays
within 4e-8 of the reference's on every step of the Section V runs, but within only 9.6e-7 on
passive-wrist x rcm-translate-gaze, so it is not the default (which solves exactly as the
reference does: the same dq to the last bit on those runs)."""

_SOLVED = {"Solved", "AlmostSolved"}
"""Clarabel statuses cvxpy reports as optimal / optimal_inaccurate (the reference moves on both)."""
_INFEASIBLE = {"PrimalInfeasible", "AlmostPrimalInfeasible"}


def _cones(mapping: CanonicalMap) -> list[Any]:
    d = mapping.dims
    cones: list[Any] = []
    if d.zero:
        cones.append(clarabel.ZeroConeT(d.zero))
    if d.nonneg:
        cones.append(clarabel.NonnegativeConeT(d.nonneg))
    cones += [clarabel.SecondOrderConeT(k) for k in d.soc]
    return cones


class ClarabelBackend(Backend):
    """Clarabel on cvxpy's canonical data, updated in place each step.

    ``options`` are Clarabel settings (``DefaultSettings`` attribute names); by default the
    reference backend's :data:`~ccmc.backends.base.CLARABEL_SETTINGS` (the same tolerances;
    :data:`FAST_SETTINGS` trades some accuracy for time). Presolve is off: Clarabel allows
    in-place updates only then.
    If the installed Clarabel refuses an update, the solver is rebuilt from the new data.
    """

    name = "clarabel"

    def __init__(self, compiled: CompiledTask, **options: Any) -> None:
        self.compiled = compiled
        self.map = CanonicalMap(compiled)
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.presolve_enable = False
        self.settings.input_sparse_dropzeros = False
        for key, value in {**CLARABEL_SETTINGS, **options}.items():
            if not hasattr(self.settings, key):
                raise InputError(f"'{key}' is not a Clarabel setting; see clarabel.DefaultSettings() for the names")
            setattr(self.settings, key, value)
        self.cones = _cones(self.map)
        self._solver: Any = None
        self.rebuilds = 0
        """How many times the solver object was built (1 when in-place updates work)."""
        self.iterations = 0
        """Interior-point iterations of the last solve."""
        self._dq = self.map.dq_slice

    def _build(self) -> None:
        P, q, A, b = self.map.matrices()
        self._solver = clarabel.DefaultSolver(P, q, A, b, self.cones, self.settings)
        self.rebuilds += 1

    def _update(self) -> None:
        m = self.map
        P, q, A, b = m.evaluate()
        # lists: Clarabel's Python binding reads a list several times faster than an ndarray
        kwargs: dict[str, Any] = {}
        if m.q_varies:
            kwargs["q"] = q.tolist()
        if m.A_varies:
            kwargs["A"] = A.tolist()
        if m.b_varies:
            kwargs["b"] = b.tolist()
        if m.P_varies:
            kwargs["P"] = P.tolist()
        try:
            self._solver.update(**kwargs)
        except Exception:  # an older Clarabel without in-place updates, or one that refuses this one
            self._build()

    def solve(self) -> SolveOutcome:
        try:
            if self._solver is None:
                self._build()
            else:
                self._update()
            solution = self._solver.solve()
        except Exception as exc:  # Clarabel raises its own (Rust panic) types
            self._solver = None
            return SolveOutcome("error", None, f"clarabel: {type(exc).__name__}: {exc}")
        status = str(solution.status)
        self.iterations = solution.iterations
        if status in _SOLVED:
            dq = np.array(solution.x[self._dq])
            if not np.isfinite(dq).all():
                return SolveOutcome("error", None, f"solver returned status {status} without a finite solution")
            return SolveOutcome("optimal", dq, status)
        if status in _INFEASIBLE:
            return SolveOutcome("infeasible", None, status)
        return SolveOutcome("error", None, f"solver status {status}")
