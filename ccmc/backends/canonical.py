"""cvxpy's canonical conic data for a compiled task, as one fixed affine map of the Parameters.

cvxpy compiles a DPP problem once into a *parameter-to-data map*: Clarabel's problem data

    min 1/2 x'Px + q'x   s.t.   A x + s = b,  s in K

is an affine function of the vector of all Parameter values. cvxpy re-applies that map on
every ``Problem.solve()`` through several layers of Python (about 1 ms a step here). This
module takes the map once, from ``problem.get_problem_data(cp.CLARABEL)`` (its
``ParamConeProg``: tensors ``P``, ``q``, ``A`` and ``param_id_to_col``), and reduces it to
a gather-multiply-sum over a fixed sparsity pattern, so a step costs a few numpy calls:

    values = coef * p[col];  data = add.reduceat(values, starts)

``p`` holds every Parameter's value flattened in C order, in ``problem.parameters()`` order,
then a 1 for the constant part. The outputs are the nonzeros of ``P`` (upper triangle, CSC)
and ``A`` (CSC) on the pattern of the first compile (explicit zeros kept), and dense ``q``, ``b``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy import settings as cps

from ccmc.compiler import CompiledTask
from ccmc.errors import CompileError
from ccmc.kinematics.transforms import Array


@dataclass(frozen=True)
class ConeDims:
    """Sizes of Clarabel's cones in row order: zero, nonnegative, second-order (one per cone)."""

    zero: int
    nonneg: int
    soc: tuple[int, ...]


class CanonicalMap:
    """Parameter values -> Clarabel data (P, q, A, b) of a compiled task, evaluated in numpy.

    ``P_pattern`` / ``A_pattern`` are scipy CSC matrices with the fixed sparsity pattern (the
    values at build time); :meth:`evaluate` returns ``(P_data, q, A_data, b)`` for the current
    Parameter values, views into one buffer that the next call overwrites. ``dq_slice`` locates
    dq in Clarabel's x.
    """

    def __init__(self, compiled: CompiledTask) -> None:
        problem = compiled.problem
        self.parameters: list[cp.Parameter] = list(problem.parameters())
        unset = [p for p in self.parameters if p.value is None]
        for p in unset:  # the map does not depend on the values; any valid value compiles it
            p.save_value(np.zeros(p.shape))
        try:
            data, _, _ = problem.get_problem_data(cp.CLARABEL)
        finally:
            for p in unset:
                p.save_value(None)
        prog = data[cps.PARAM_PROB]
        dims = data["dims"]
        if dims.exp or dims.psd or dims.p3d or getattr(dims, "pnd", []):
            raise CompileError("the compiled problem has exponential, power or PSD cones; ccmc builds QPs and SOCPs")
        self.dims = ConeDims(int(dims.zero), int(dims.nonneg), tuple(int(d) for d in dims.soc))
        nx = int(prog.x.size)
        start = prog.var_id_to_col[compiled.dq.id]
        self.dq_slice = slice(start, start + compiled.dq.size)
        self.nx = nx

        # column permutation: our p (C-order flattening, problem.parameters() order) -> cvxpy's;
        # a Parameter that canonicalization dropped (it multiplies nothing) has no column
        by_id = {p.id: p for p in self.parameters}
        if set(prog.param_id_to_col) - {-1} - set(by_id):
            raise CompileError(
                "cvxpy replaced some of the problem's Parameters while compiling, so backend 'clarabel' "
                "cannot feed them; use backend='cvxpy' for this task"
            )
        self.parameters = [p for p in self.parameters if p.id in prog.param_id_to_col]
        cols: list[Array] = []
        for p in self.parameters:
            shape = p.shape if p.shape else (1,)
            fortran = np.arange(int(np.prod(shape))).reshape(shape, order="F")
            cols.append(prog.param_id_to_col[p.id] + fortran.ravel(order="C"))
        cols.append(np.array([prog.param_id_to_col[-1]]))
        order = np.concatenate(cols)  # order[k] = cvxpy column of our p[k]
        ours = np.empty_like(order)
        ours[order] = np.arange(len(order))  # ours[cvxpy column] = our column
        self.sizes = [int(np.prod(p.shape)) if p.shape else 1 for p in self.parameters]
        self._scalar = [not p.shape for p in self.parameters]
        self.n_params = len(order)

        # each tensor is (rows of the flattened data) x (parameter columns); rows are the
        # Fortran-flattened matrix entries: row = column * m + row_in_matrix
        m = self.dims.zero + self.dims.nonneg + sum(self.dims.soc)
        A_tensor = sp.coo_matrix(prog.A)
        a_row, a_col = A_tensor.row % m, A_tensor.row // m  # a_col == nx: the constant b
        in_A = a_col < nx
        P_tensor = sp.coo_matrix((nx * nx, len(order))) if prog.P is None else sp.coo_matrix(prog.P)
        p_row, p_col = P_tensor.row % nx, P_tensor.row // nx
        upper = p_row <= p_col
        q_tensor = sp.coo_matrix(prog.q)
        in_q = q_tensor.row < nx  # the last row is the objective's constant offset

        # fixed patterns: every entry any Parameter (or constant) can touch
        self.P_pattern = _pattern(p_row[upper], p_col[upper], nx, nx)
        self.A_pattern = _pattern(a_row[in_A], a_col[in_A], m, nx)
        nP, nA = self.P_pattern.nnz, self.A_pattern.nnz
        self._sections = (nP, nP + nx, nP + nx + nA, nP + nx + nA + m)

        # output index of every tensor entry, with its sign in Clarabel's convention
        # (cvxpy's conic form is A_t x + b in K, so Clarabel's A = -A_t and b = b)
        out_rows = [
            _positions(self.P_pattern, p_row[upper], p_col[upper]),
            nP + q_tensor.row[in_q],
            nP + nx + _positions(self.A_pattern, a_row[in_A], a_col[in_A]),
            nP + nx + nA + a_row[~in_A],
        ]
        coefs = [P_tensor.data[upper], q_tensor.data[in_q], -A_tensor.data[in_A], A_tensor.data[~in_A]]
        tensor_cols = [P_tensor.col[upper], q_tensor.col[in_q], A_tensor.col[in_A], A_tensor.col[~in_A]]
        n_out = self._sections[-1]
        empty = np.ones(n_out, dtype=bool)
        for r in out_rows:
            empty[r] = False
        empty_rows = np.flatnonzero(empty)  # a zero entry on the constant for these: no empty row
        row = np.concatenate([*out_rows, empty_rows])
        col = np.concatenate([*tensor_cols, np.full(len(empty_rows), prog.param_id_to_col[-1])])
        coef = np.concatenate([*coefs, np.zeros(len(empty_rows))])
        M = sp.csr_matrix((coef, (row, ours[col])), shape=(n_out, len(order)))
        M.sum_duplicates()
        M.sort_indices()
        counts = np.diff(M.indptr)
        self._coef = M.data.copy()
        self._cols = M.indices.astype(np.intp)
        self._starts = M.indptr[:-1].astype(np.intp)
        self._single = bool(np.all(counts == 1))
        self._values = np.zeros(len(self._coef))
        self._out = np.zeros(n_out)
        self._p = np.zeros(len(order))
        self._p[-1] = 1.0
        self._p_head = self._p[:-1]
        # which outputs depend on a Parameter at all (the rest are fixed after the first step)
        varying = np.zeros(n_out, dtype=bool)
        np.logical_or.at(varying, np.repeat(np.arange(n_out), counts), (M.indices != len(order) - 1) & (M.data != 0))
        self.P_varies = bool(varying[:nP].any())
        self.q_varies = bool(varying[nP : nP + nx].any())
        self.A_varies = bool(varying[nP + nx : nP + nx + nA].any())
        self.b_varies = bool(varying[nP + nx + nA :].any())
        out = self._out
        self._views = (out[:nP], out[nP : nP + nx], out[nP + nx : nP + nx + nA], out[nP + nx + nA :])

    def parameter_vector(self) -> Array:
        """The current Parameter values, flattened in our order, with the trailing 1."""
        if self.parameters:
            values: list[Any] = [p.value for p in self.parameters]
            flat = [np.ravel(v) if s else v.ravel() for v, s in zip(values, self._scalar, strict=True)]
            np.concatenate(flat, out=self._p_head)
        return self._p

    def evaluate(self, p: Array | None = None) -> tuple[Array, Array, Array, Array]:
        """``(P_data, q, A_data, b)`` at the current Parameter values (or at vector ``p``)."""
        pv = self.parameter_vector() if p is None else p
        if self._single:
            np.take(pv, self._cols, out=self._values)
            np.multiply(self._values, self._coef, out=self._out)
        else:
            np.take(pv, self._cols, out=self._values)
            np.multiply(self._values, self._coef, out=self._values)
            np.add.reduceat(self._values, self._starts, out=self._out)
        return self._views

    def matrices(self) -> tuple[sp.csc_matrix, Array, sp.csc_matrix, Array]:
        """The current data as matrices on the fixed patterns: ``(P, q, A, b)``."""
        P_data, q, A_data, b = self.evaluate()
        P = sp.csc_matrix((P_data.copy(), self.P_pattern.indices, self.P_pattern.indptr), shape=self.P_pattern.shape)
        A = sp.csc_matrix((A_data.copy(), self.A_pattern.indices, self.A_pattern.indptr), shape=self.A_pattern.shape)
        return P, q.copy(), A, b.copy()


def _pattern(rows: Array, cols: Array, m: int, n: int) -> sp.csc_matrix:
    """A CSC matrix with ones at the unique (row, col) pairs (sorted indices, no duplicates)."""
    keys = np.unique(np.asarray(cols, dtype=np.int64) * m + np.asarray(rows, dtype=np.int64))
    r, c = keys % m, keys // m
    out = sp.csc_matrix((np.ones(len(keys)), (r, c)), shape=(m, n))
    out.sort_indices()
    return out


def _positions(pattern: sp.csc_matrix, rows: Array, cols: Array) -> Array:
    """Index into ``pattern.data`` of each (row, col) entry (every pair is in the pattern)."""
    m = pattern.shape[0]
    keys = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr)) * m + pattern.indices
    wanted = np.asarray(cols, dtype=np.int64) * m + np.asarray(rows, dtype=np.int64)
    pos = np.searchsorted(keys, wanted)
    assert np.array_equal(keys[pos], wanted)
    return pos


def describe(mapping: CanonicalMap) -> dict[str, Any]:
    """Sizes of the canonical problem, for benchmarks and debugging."""
    d = mapping.dims
    return {
        "variables": mapping.nx,
        "rows": d.zero + d.nonneg + sum(d.soc),
        "zero": d.zero,
        "nonneg": d.nonneg,
        "soc": list(d.soc),
        "P_nnz": mapping.P_pattern.nnz,
        "A_nnz": mapping.A_pattern.nnz,
        "parameters": mapping.n_params - 1,
    }
