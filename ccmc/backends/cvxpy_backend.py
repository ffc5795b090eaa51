"""The reference backend: cvxpy's ``Problem.solve()`` with Clarabel."""

from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp
import numpy as np

from ccmc.backends.base import CLARABEL_SETTINGS, Backend, SolveOutcome
from ccmc.compiler import CompiledTask

_OPTIMAL = {cp.OPTIMAL, cp.OPTIMAL_INACCURATE}
_INFEASIBLE = {cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE}


class CvxpyBackend(Backend):
    """``problem.solve(solver=CLARABEL)`` every step: simple, slow (cvxpy re-applies Parameters)."""

    name = "cvxpy"

    def __init__(self, compiled: CompiledTask, solver: str = cp.CLARABEL, **options: Any) -> None:
        self.compiled = compiled
        self.solver = solver
        self.options = {**CLARABEL_SETTINGS, **options} if solver == cp.CLARABEL else options
    def solve(self) -> SolveOutcome:
        problem = self.compiled.problem
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "solution may be inaccurate": the status says it
                problem.solve(solver=self.solver, **self.options)
        except (cp.SolverError, ValueError, ArithmeticError) as exc:
            return SolveOutcome("error", None, f"{type(exc).__name__}: {exc}")
        status = problem.status
        if status in _OPTIMAL:
            value = self.compiled.dq.value
            if value is None or not np.all(np.isfinite(value)):
                return SolveOutcome("error", None, f"solver returned status {status} without a finite solution")
            return SolveOutcome("optimal", np.array(value, dtype=float), status)
        if status in _INFEASIBLE:
            return SolveOutcome("infeasible", None, status)
        return SolveOutcome("error", None, f"solver status {status}")
