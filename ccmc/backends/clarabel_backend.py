"""The default backend: Clarabel on the step's stacked problem, with no cvxpy call per step.

The stacked data of :class:`~ccmc.problem.StepProblem` in the direct form of
:mod:`ccmc.backends.clarabel_direct` (n variables, no auxiliary ones): a quick solve and an
exact polish of its active set, or an exact solve. One persistent Clarabel solver of each
kind, updated in place. Handles every task ccmc compiles (QPs and second-order cones).
"""

from __future__ import annotations

from typing import Any

import clarabel
import numpy as np

from ccmc.backends import kkt
from ccmc.backends.base import CLARABEL_SETTINGS, Backend, SolveOutcome
from ccmc.backends.clarabel_direct import DirectForm
from ccmc.compiler import CompiledTask
from ccmc.errors import InputError
from ccmc.problem import StepProblem

_SOLVED = {"Solved", "AlmostSolved"}
"""Clarabel statuses cvxpy reports as optimal / optimal_inaccurate (the reference moves on both)."""
_INFEASIBLE = {"PrimalInfeasible", "AlmostPrimalInfeasible"}


DIRECT_SETTINGS: dict[str, float] = {**CLARABEL_SETTINGS, "tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
"""Tolerances of the direct form (the fast path): ``H = M'M`` squares the conditioning of the
least-squares objective that the canonical form keeps in auxiliary variables, so at the
canonical 1e-10 its dq strayed up to 6e-6 from the exact optimum on zoom-gaze (8 axes); at
1e-12 it stays within 1.3e-7 on all 8 Section V runs, at about one more iteration."""


QUICK_SETTINGS: dict[str, Any] = {
    **CLARABEL_SETTINGS,
    "iterative_refinement_enable": False,
    "equilibrate_enable": False,
}
"""The fast path's first solve: the usual tolerances without iterative refinement or
equilibration (9 interior-point iterations on average on the Section V runs, instead of 11).
Only its active set is used: the polish then solves the KKT system on it exactly, which
certified the optimum on 94% of those steps; the other steps take the exact solve."""


def _settings(values: dict[str, Any]) -> Any:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.input_sparse_dropzeros = False
    for key, value in values.items():
        if not hasattr(settings, key):
            raise InputError(f"'{key}' is not a Clarabel setting; see clarabel.DefaultSettings() for the names")
        setattr(settings, key, value)
    return settings


class ClarabelBackend(Backend):
    """Clarabel on the stacked problem in the direct form, updated in place each step.

    ``options`` are Clarabel settings (``DefaultSettings`` attribute names), applied over
    :data:`DIRECT_SETTINGS` (and :data:`QUICK_SETTINGS` for the quick solve). Presolve is off:
    Clarabel allows in-place updates only then.
    """

    name = "clarabel"

    def __init__(self, compiled: CompiledTask, *, polish: bool = True, warm_kkt: bool = True, **options: Any) -> None:
        self.compiled = compiled
        self.direct_settings = _settings({**DIRECT_SETTINGS, **options})
        """Settings of the exact solve (:data:`DIRECT_SETTINGS`, then ``options``)."""
        self.quick_settings = _settings({**QUICK_SETTINGS, **options})
        self.rebuilds = 0
        """How many times a solver object was built (2 when in-place updates work)."""
        self.iterations = 0
        """Interior-point iterations of the last solve."""
        self._direct: DirectForm | None = None
        self._quick: Any = None
        self._exact: Any = None
        self.polish = polish
        """Without cones: quick solve, then the exact polish (``polish=False``: exact solve only)."""
        self.polished = 0
        """Steps answered by the polish (the others by the exact solve)."""
        self.warm = kkt.WarmStart() if warm_kkt else None
        """The first try of each step: the last step's active rows (and cones), solved by Newton
        on the KKT conditions and kept only when they certify the optimum (``warm_kkt=False``:
        none, Clarabel solves every step)."""

    @property
    def certified(self) -> int:
        """Steps the warm-started active set answered (the others: Clarabel)."""
        return 0 if self.warm is None else self.warm.taken

    def solve(self, problem: StepProblem) -> SolveOutcome:
        """The stacked problem in :class:`~ccmc.backends.clarabel_direct.DirectForm`.

        Without cones: a quick solve (:data:`QUICK_SETTINGS`), then the exact polish on its
        active set (:meth:`DirectForm.polish`); when the polish does not certify the optimum,
        or the quick solve is not Solved, the exact solve (:data:`DIRECT_SETTINGS`) decides.
        With cones: the exact solve. Each is one persistent Clarabel solver updated in place.
        Before all of them, the warm start (:class:`~ccmc.backends.kkt.WarmStart`) tries the last
        step's active set and answers when the KKT conditions certify it.
        """
        warm = self.warm
        if warm is not None:
            x = warm.solve(problem)
            if x is not None:
                return SolveOutcome.optimal(x, "optimal (warm-started active set, KKT conditions checked)")
        fused = problem
        try:
            form = self._direct
            if form is None or form.fused is not fused:
                form = self._direct = DirectForm(fused)
                self._quick = self._exact = None
            form.refresh()
            data = {"P": form.p_data().tolist(), "q": form.q.tolist(), "A": form.a_data().tolist()}
            data["b"] = form.b.tolist()
            at = slice(0, fused.n)
            self.iterations = 0
            if not fused.cones and self.polish:
                self._quick = solver = self._run(self._quick, form, self.quick_settings, data)
                solution = solver.solve()
                self.iterations = solution.iterations
                if str(solution.status) in _SOLVED:
                    x = form.polish(solution.z, solution.s)
                    if x is not None:
                        self.polished += 1
                        if warm is not None:
                            warm.remember(problem, x)
                        return SolveOutcome.optimal(x, "Solved (polished)")
            self._exact = solver = self._run(self._exact, form, self.direct_settings, data)
            solution = solver.solve()
            self.iterations += solution.iterations
            if not fused.cones and self.polish and str(solution.status) in _SOLVED:
                x = form.polish(solution.z, solution.s)
                if x is not None:
                    self.polished += 1
                    if warm is not None:
                        warm.remember(problem, x)
                    return SolveOutcome.optimal(x, "Solved (polished)")
        except Exception as exc:  # Clarabel raises its own (Rust panic) types
            self._quick = self._exact = None
            return SolveOutcome("error", None, f"clarabel: {type(exc).__name__}: {exc}")
        outcome = self._outcome(solution, at)
        if outcome.dq is not None and warm is not None:
            warm.remember(problem, outcome.dq)
        return outcome

    def _run(self, solver: Any, form: DirectForm, settings: Any, data: dict[str, Any]) -> Any:
        """``solver`` updated in place with ``data``, or a new one."""
        if solver is not None:
            # lists: Clarabel's Python binding reads a list several times faster than an ndarray
            solver.update(**data)
            return solver
        self.rebuilds += 1
        return clarabel.DefaultSolver(*form.matrices(), form.cones(), settings)

    def _outcome(self, solution: Any, at: slice) -> SolveOutcome:
        status = str(solution.status)
        self.iterations = solution.iterations
        if status in _SOLVED:
            dq = np.array(solution.x[at])
            if not np.isfinite(dq).all():
                return SolveOutcome("error", None, f"solver returned status {status} without a finite solution")
            return SolveOutcome("optimal", dq, status)
        if status in _INFEASIBLE:
            return SolveOutcome("infeasible", None, status)
        return SolveOutcome("error", None, f"solver status {status}")
