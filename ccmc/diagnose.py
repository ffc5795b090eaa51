"""Why a step is infeasible: the hard-constraint rows that conflict, with the amounts.

The elastic copy of a compiled task (:class:`ElasticProblem`) has one slack per hard row
(``0 <= s <= cap``, the caps Parameters) and minimizes their sum; generated, like the task's
problem, from its terms' Parameters. :func:`diagnose` sets them from the infeasible step's
stacked problem, finds a conflicting set of rows by an elastic filter, then how far each row
alone would have to give way, in the words of its term: ``joint-limits d3 upper: needs
100.5 mm, limit 100 mm``.
"""

from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp
import numpy as np

from ccmc.backends.base import CLARABEL_SETTINGS
from ccmc.checker import row_values
from ccmc.compiler import CompiledTask
from ccmc.kinematics.transforms import Array
from ccmc.problem import StepProblem

ELASTIC_FREE = 1e6
"""Cap of a slack that is free to grow (mm or rad): far beyond any step a robot could take."""


class ElasticProblem:
    """The hard constraints with one slack per row, ``0 <= s <= cap`` (cap a Parameter).

    With every cap free, the minimum total slack names a set of rows that conflict; with one
    row's cap free and the rest zero, it tells how far that row alone would have to move.
    """

    def __init__(self, compiled: CompiledTask) -> None:
        dq = compiled.dq
        cons: list[cp.Constraint] = []
        total: Any = 0
        self.rows: list[tuple[Any, cp.Variable, cp.Parameter, list[str]]] = []
        regular: Any = cp.Constant(0.0)
        limits = compiled.robot.limits
        for part in compiled.parts:
            if part.stack == "objective":
                regular = regular + cp.sum_squares(part.rows @ dq + part.V)
                continue
            names = list(part.term.block(limits).names)
            slack = cp.Variable(len(names), nonneg=True, name=f"slack_{len(self.rows)}")
            cap = cp.Parameter(len(names), nonneg=True, name=f"cap_{len(self.rows)}")
            cap.value = np.full(len(names), ELASTIC_FREE)
            if part.stack == "cone":
                assert part.eps is not None
                cons.append(cp.norm(part.rows @ dq - part.V, 2) <= part.eps + slack[0])
            else:
                cons.append(part.rows @ dq <= part.V + slack)
            cons.append(slack <= cap)
            total = total + cp.sum(slack)
            self.rows.append((part.term, slack, cap, names))
        self.problem = cp.Problem(cp.Minimize(total + 1e-6 * regular), cons)
        self.dq = dq

    def caps(self, only: tuple[int, int] | None = None, hard: list[tuple[int, int]] | None = None) -> None:
        """Free every slack but those in ``hard`` (``only=None``), or free just row ``only``.

        Rows are ``(term index, row index)`` pairs.
        """
        for k, (_, _, cap, names) in enumerate(self.rows):
            value = np.full(len(names), ELASTIC_FREE if only is None else 0.0)
            if only is not None and only[0] == k:
                value[only[1]] = ELASTIC_FREE
            for hk, hi in hard or ():
                if hk == k:
                    value[hi] = 0.0
            cap.value = value

    def solve(self) -> bool:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.problem.solve(solver=cp.CLARABEL, **CLARABEL_SETTINGS)
        except (cp.SolverError, ValueError, ArithmeticError):
            return False
        return self.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.dq.value is not None


def diagnose(compiled: CompiledTask, problem: StepProblem, q: Array, max_rows: int = 6) -> list[str]:
    """For the loaded (infeasible) step: the rows that conflict, largest conflict first."""
    compiled.set_parameters(problem)
    elastic: ElasticProblem = compiled.elastic()
    # elastic filter: rows that need slack join the conflict set and become hard, until
    # the elastic problem itself is infeasible; the set then holds a conflict of the rows
    hard: list[tuple[int, int]] = []
    conflict: list[tuple[float, int, int]] = []
    for _ in range(max_rows):
        elastic.caps(None, hard=hard)
        if not elastic.solve():
            break
        found = []
        for k, (_, slack, _, _) in enumerate(elastic.rows):
            values = np.atleast_1d(np.asarray(slack.value, dtype=float))
            found += [(float(values[i]), k, int(i)) for i in np.flatnonzero(values > 1e-7)]
        if not found:
            break
        found.sort(key=lambda item: -item[0])
        conflict += found
        hard += [(k, i) for _, k, i in found]
    out = []
    for _, k, i in conflict[:max_rows]:
        term, _, _, names = elastic.rows[k]
        elastic.caps((k, i))
        if elastic.solve():
            dq = np.asarray(elastic.dq.value, dtype=float)
            value, beta = row_values(problem, problem.rows_of(term), dq)
            out.append(f"{names[i]}: {term.describe(i, float(value[i]), float(beta[i]), q, dq)}")
        else:
            out.append(f"{names[i]}: in conflict (relaxing it alone is not enough)")
    elastic.caps(None)
    if len(conflict) > max_rows:
        out.append(f"... and {len(conflict) - max_rows} more rows")
    return out
