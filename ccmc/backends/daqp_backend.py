"""The QP backend: DAQP, a dense dual active-set solver, for tasks without cone constraints.

The compiled task's terms already hold this step's numpy values of their Parameters (the
same values cvxpy would read): each objective ``||W J dq - W t||^2`` and each row constraint
``G dq <= h``. Stacked, they are the QP

    min 1/2 dq' H dq + f' dq   s.t.   A dq <= b,    H = M'M, f = -M'r

with ``M = [W_1 J_1; W_2 J_2; ...]`` and ``r = [W_1 t_1; ...]``: a handful of numpy calls,
then one persistent ``daqp.Model`` updated in place (the previous active set is its warm
start). On the fast path the same QP comes stacked from :class:`~ccmc.fused.FusedTask`, and
with the compiled loops the last step's active rows are tried first
(:meth:`DaqpBackend.solve_fused`). Optional dependency: ``pip install 'ccmc[fast]'``.
"""

from __future__ import annotations

from typing import Any

import cvxpy as cp
import numpy as np

from ccmc import kernels
from ccmc.backends.base import Backend, SolveOutcome
from ccmc.compiler import CompiledTask
from ccmc.errors import CompileError, InputError
from ccmc.fused import FusedTask
from ccmc.kinematics.transforms import Array
from ccmc.terms import FrameObjective, NormConstraint, RowsConstraint

DAQP_SETTINGS: dict[str, float] = {"primal_tol": 1e-9}
"""DAQP's default primal tolerance (1e-6) is the controller's own check (VERIFY_TOL): a row
violated by 1e-7 would be left out of the active set. 1e-9 keeps dq within ~1e-9 of the optimum."""

_INFEASIBLE = -1
"""DAQP exit flag for a primal-infeasible problem (>= 1: solved; other negatives: failures)."""
_NO_BOUND = 1e30  # DAQP's infinity


def _certified(x: Array) -> SolveOutcome:
    return SolveOutcome.optimal(x, "optimal (warm-started active set, KKT conditions checked)")


def _box_rows(con: RowsConstraint) -> list[tuple[int, float]] | None:
    """(joint, sign) per row if every row of the constant G is +-1 on one joint, else None."""
    G = con.G_value
    if isinstance(con._G, cp.Parameter) or G.size == 0:  # G changes per step: a general row
        return None
    out = []
    for row in G:
        nz = np.flatnonzero(row)
        if len(nz) != 1 or abs(row[nz[0]]) != 1.0:
            return None
        out.append((int(nz[0]), float(row[nz[0]])))
    return out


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
    """DAQP on the dense QP of the terms' current values; a norm (cone) constraint is refused."""

    name = "daqp"
    fuses = True

    def __init__(self, compiled: CompiledTask, *, warm_kkt: bool = True, **options: Any) -> None:
        self._daqp = _import_daqp()
        self.compiled = compiled
        for con in compiled.constraints:
            if isinstance(con, NormConstraint):
                raise CompileError(
                    f"backend 'daqp' solves QPs only, and constraint '{con.name}' (kind: norm) is a second-order "
                    "cone; in the task file use kind: polygon (eq. 4, e.g. sides: 8, fit: inner) for it, "
                    "or choose backend 'clarabel' or 'cvxpy'"
                )
            if not isinstance(con, RowsConstraint):
                raise CompileError(
                    f"backend 'daqp' cannot solve constraint '{con.name}' ({type(con).__name__}); "
                    "choose backend 'clarabel' or 'cvxpy'"
                )
        for obj in compiled.objectives:
            if not isinstance(obj, FrameObjective):
                raise CompileError(
                    f"backend 'daqp' cannot solve objective '{obj.name}' ({type(obj).__name__}); "
                    "choose backend 'clarabel' or 'cvxpy'"
                )
        unknown = set(options) - set(DAQP_SETTINGS) - {"dual_tol", "iter_limit", "eps_prox", "zero_tol", "pivot_tol"}
        if unknown:
            raise InputError(
                f"unknown daqp option(s) {', '.join(sorted(unknown))}; "
                "options: primal_tol, dual_tol, zero_tol, pivot_tol, iter_limit, eps_prox"
            )
        self.settings = {**DAQP_SETTINGS, **options}
        self.objectives: list[FrameObjective] = [o for o in compiled.objectives if isinstance(o, FrameObjective)]
        rows = [c for c in compiled.constraints if isinstance(c, RowsConstraint)]
        # box terms (constant rows +-e_j: joint limits, locks) become DAQP's simple bounds on dq
        self.boxes = [c for c in rows if _box_rows(c) is not None]
        self.rows = [c for c in rows if _box_rows(c) is None]
        n = compiled.dq.size
        k = sum(len(o.rows.dofs) for o in self.objectives)
        m = sum(c.m for c in self.rows)
        self.M = np.zeros((k, n))
        self.r = np.zeros(k)
        self.H = np.zeros((n, n))
        self.f = np.zeros(n)
        self.A = np.zeros((m, n))
        self.b_upper = np.zeros(n + m)  # [simple bounds on dq (n); general rows (m)]
        self.b_lower = np.full(n + m, -_NO_BOUND)
        self.b_upper[:n] = _NO_BOUND
        self._rows_upper = self.b_upper[n:]
        self._n = n
        self._setup_box(n)
        self._model: Any = None
        self.warm_kkt = warm_kkt
        """Try the compiled warm-started active set first on the fast path (see :meth:`solve_fused`)."""
        self.certified = 0
        """Fast-path steps the warm-started active set answered (the others: DAQP)."""
        self._mask: np.ndarray | None = None
        self.iterations = 0
        """Active-set iterations of the last solve."""

    def _setup_box(self, n: int) -> None:
        """Index arrays: bound j = min over the rows that bound dq_j of their h (inf if none)."""
        ups: list[list[int]] = [[] for _ in range(n)]
        los: list[list[int]] = [[] for _ in range(n)]
        offset = 0
        for c in self.boxes:
            for r, (j, sign) in enumerate(_box_rows(c) or []):
                (ups if sign > 0 else los)[j].append(offset + r)
            offset += c.m
        self._h_box = np.zeros(offset + 1)
        self._h_box[-1] = _NO_BOUND  # the sentinel for a side no row bounds
        width = max(1, *(len(x) for x in ups + los))
        pad = offset

        def table(lists: list[list[int]]) -> np.ndarray:
            return np.array([x + [pad] * (width - len(x)) for x in lists], dtype=np.intp)

        self._up_index, self._lo_index = table(ups), table(los)
        self._single = width == 1
        if self._single:
            self._up_index, self._lo_index = self._up_index[:, 0].copy(), self._lo_index[:, 0].copy()

    def _assemble(self) -> None:
        objs = self.objectives
        M = self.M
        if len(objs) == 1:
            M[:] = objs[0].WJ_value
            self.r[:] = objs[0].Wt_value
        else:
            np.concatenate([o.WJ_value for o in objs], out=M)
            np.concatenate([o.Wt_value for o in objs], out=self.r)
        np.dot(M.T, M, out=self.H)
        np.dot(self.r, M, out=self.f)
        np.negative(self.f, out=self.f)
        if self.rows:
            np.concatenate([c.G_value for c in self.rows], out=self.A)
            np.concatenate([c.h_value for c in self.rows], out=self._rows_upper)
        if self.boxes:
            n = self._n
            h = self._h_box
            np.concatenate([c.h_value for c in self.boxes], out=h[:-1])
            if self._single:
                np.take(h, self._up_index, out=self.b_upper[:n])
                np.negative(h.take(self._lo_index), out=self.b_lower[:n])
            else:
                np.min(h.take(self._up_index), axis=1, out=self.b_upper[:n])
                np.negative(h.take(self._lo_index).min(axis=1), out=self.b_lower[:n])

    def solve(self) -> SolveOutcome:
        try:
            self._assemble()
        except Exception as exc:  # a fault in the assembly never escapes as an exception
            return SolveOutcome("error", None, f"daqp: {type(exc).__name__}: {exc}")
        return self._run(self.H, self.f, self.A, self.b_upper, self.b_lower, bool(self.rows))

    def solve_fused(self, fused: FusedTask) -> SolveOutcome:
        """Solve the fast path's stacked data (:class:`~ccmc.fused.FusedTask`) as loaded.

        With the compiled loops (``ccmc[fast]``) and ``warm_kkt``, first the last step's
        active rows in compiled code (:func:`ccmc.kernels.active_set`): its answer is taken
        only when it satisfies the KKT conditions, which makes it the optimum DAQP would
        return (to DAQP's own tolerance). Otherwise, and for infeasible steps, DAQP decides.
        """
        if self.warm_kkt and fused.compiled_loops:
            mask = self._mask
            if mask is None or len(mask) != len(fused.h_all):
                mask = self._mask = np.zeros(len(fused.h_all), dtype=np.bool_)
            x = np.empty(fused.n)
            if kernels.active_set(fused._F64, fused._I64, mask, x):
                self.certified += 1
                return _certified(x)
            mask[:] = False
        H, f, A, upper, lower = fused.daqp_data()
        return self._run(H, f, A, upper, lower, fused.m > 0, checked=True)

    def _run(
        self, H: Array, f: Array, A: Array, upper: Array, lower: Array, rows: bool, checked: bool = False
    ) -> SolveOutcome:
        """Solve; ``checked``: the caller checks that x is finite (the fast path's checks do)."""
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
            if not checked and not np.isfinite(x).all():
                return SolveOutcome("error", None, "daqp returned a solution that is not finite")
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
