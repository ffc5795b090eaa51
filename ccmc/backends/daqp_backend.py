"""The QP backend: DAQP, a dense dual active-set solver, for tasks without cone constraints.

The step's stacked problem (:class:`~ccmc.problem.StepProblem`) is the QP

    min 1/2 dq' H dq + f' dq   s.t.   lower <= dq <= upper,   G dq <= h

which goes to one persistent ``daqp.Model`` updated in place (the previous active set is its
warm start): joint limits and locks as DAQP's simple bounds, the other rows as general ones.
With the compiled loops the last step's active rows are tried first
(:meth:`DaqpBackend.solve`). Optional dependency: ``pip install 'ccmc[fast]'``.
"""

from __future__ import annotations

from typing import Any

from ccmc.backends import kkt
from ccmc.backends.base import Backend, SolveOutcome
from ccmc.compiler import CompiledTask
from ccmc.errors import CompileError, InputError
from ccmc.kinematics.transforms import Array
from ccmc.problem import StepProblem

DAQP_SETTINGS: dict[str, float] = {"primal_tol": 1e-9}
"""DAQP's default primal tolerance (1e-6) is the controller's own check (VERIFY_TOL): a row
violated by 1e-7 would be left out of the active set. 1e-9 keeps dq within ~1e-9 of the optimum."""

_INFEASIBLE = -1
"""DAQP exit flag for a primal-infeasible problem (>= 1: solved; other negatives: failures)."""


def _certified(x: Array) -> SolveOutcome:
    return SolveOutcome.optimal(x, "optimal (warm-started active set, KKT conditions checked)")


def _import_daqp() -> Any:
    try:
        import daqp
    except ImportError:
        raise InputError(
            "backend 'daqp' needs the daqp package: pip install 'ccmc[fast]' (or pip install daqp); "
            "backends without it: clarabel, cvxpy"
        ) from None
    return daqp


class DaqpBackend(Backend):
    """DAQP on the stacked QP; a task with a cone (norm or rcm cone) constraint is refused."""

    name = "daqp"
    cones = False

    def __init__(self, compiled: CompiledTask, *, warm_kkt: bool = True, **options: Any) -> None:
        self._daqp = _import_daqp()
        self.compiled = compiled
        for name in compiled.cone_terms():
            raise CompileError(
                f"backend 'daqp' solves QPs only, and constraint '{name}' is a second-order cone; in the task "
                "file use its polygon form (kind: polygon, eq. 4, e.g. sides: 8, fit: inner; for rcm: "
                "form: polygon), or choose backend 'clarabel' or 'cvxpy'"
            )
        unknown = set(options) - set(DAQP_SETTINGS) - {"dual_tol", "iter_limit", "eps_prox", "zero_tol", "pivot_tol"}
        if unknown:
            raise InputError(
                f"unknown daqp option(s) {', '.join(sorted(unknown))}; "
                "options: primal_tol, dual_tol, zero_tol, pivot_tol, iter_limit, eps_prox"
            )
        self.settings = {**DAQP_SETTINGS, **options}
        self._model: Any = None
        self.warm_kkt = warm_kkt
        """Try the compiled warm-started active set first (see :meth:`solve`)."""
        self.warm = kkt.WarmStart()
        self.iterations = 0
        """Active-set iterations of the last solve."""

    @property
    def certified(self) -> int:
        """Steps the warm-started active set answered (the others: DAQP)."""
        return self.warm.taken

    def solve(self, problem: StepProblem) -> SolveOutcome:
        """Solve the loaded stacked problem.

        With the compiled loops (``ccmc[fast]``) and ``warm_kkt``, first the last step's
        active rows in compiled code (:func:`ccmc.backends.kkt.active_set`): its answer is taken
        only when it satisfies the KKT conditions, which makes it the optimum DAQP would
        return (to DAQP's own tolerance). Otherwise, and for infeasible steps, DAQP decides.
        """
        if self.warm_kkt:
            x = self.warm.solve(problem)
            if x is not None:
                return _certified(x)
        H, f, A, upper, lower = problem.daqp_data()
        outcome = self._run(H, f, A, upper, lower, problem.m > 0)
        if self.warm_kkt and outcome.dq is not None:
            self.warm.remember(problem, outcome.dq)
        return outcome

    def _run(self, H: Array, f: Array, A: Array, upper: Array, lower: Array, rows: bool) -> SolveOutcome:
        """Solve in the persistent model (set up at the first step, updated in place after)."""
        try:
            model = self._model
            if model is None:
                model = self._daqp.Model()
                flag, _ = model.setup(H, f, A, upper, lower)
                if flag == _INFEASIBLE:
                    return SolveOutcome("infeasible", None, "infeasible")
                if flag < 0:  # the model is not kept: the next step sets a new one up
                    return SolveOutcome("error", None, f"daqp could not set the problem up ({_flag(flag)})")
                settings = model.settings
                settings.update(self.settings)
                model.settings = settings
                self._model = model
            elif rows:
                model.update(H=H, f=f, A=A, bupper=upper, blower=lower)
            else:  # no general rows: DAQP's update indexes into A, so leave the empty A out
                model.update(H=H, f=f, bupper=upper, blower=lower)
            x, _, flag, info = model.solve()
        except Exception as exc:  # a fault in the solver never escapes as an exception
            self._model = None
            return SolveOutcome("error", None, f"daqp: {type(exc).__name__}: {exc}")
        self.iterations = int(info["iterations"])
        if flag >= 1:
            return SolveOutcome("optimal", x, "optimal")
        if flag == _INFEASIBLE:
            # the next setup starts from a clean active set
            self._model = None
            return SolveOutcome("infeasible", None, "infeasible")
        self._model = None
        return SolveOutcome("error", None, f"daqp: {_flag(flag)}")


_EXIT_FLAGS = {
    -2: "cycling", -3: "unbounded", -4: "iteration limit", -5: "the objective is not convex",
    -6: "overdetermined initial active set",
}  # fmt: skip


def _flag(flag: int) -> str:
    """DAQP's exit flag in words."""
    return f"exit flag {flag}: {_EXIT_FLAGS.get(flag, 'unknown')}"
