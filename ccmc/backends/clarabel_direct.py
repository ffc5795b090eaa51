"""Clarabel on the fast path's stacked QP / SOCP, with no auxiliary variables.

cvxpy's canonical form of ``sum_squares(W J dq - W t)`` carries the residual as extra
variables and equality rows (for Table I on the 8-axis robot: 23 variables, 10 equalities
besides the inequalities). The stacked problem (:class:`~ccmc.problem.StepProblem`) already
has the dense ``H = M'M`` and ``f = M'r`` of the same objective, so this form hands Clarabel just

    min 1/2 dq' (s H) dq + (s f)' dq   s.t.   G dq <= h,  lower <= dq <= upper,
                                              (eps, J_S dq - t_S) in SOC (one per norm bound)

(``s = DIRECT_SCALE``): n variables, one Nonnegative cone and
the second-order cones. The sparsity pattern is fixed: dense rows for ``G`` and the cones
(explicit zeros kept), one entry per joint bound, so every step is one in-place
``DefaultSolver.update`` of the data in CSC order.
"""

from __future__ import annotations

from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dgesv

from ccmc.backends import kkt
from ccmc.jit import njit
from ccmc.kinematics.transforms import Array
from ccmc.problem import StepProblem

DIRECT_SCALE = 1e4
"""The objective's scale in the direct form. The compiled problem's OBJECTIVE_SCALE (1e6)
serves the canonical form; here, with the polish making the answer exact, the scale only
sets how many interior-point iterations the quick solve takes. Measured on the 8 Section V
runs (median iterations per run): 1e6 gave 8-9, but 15 on pivot-gaze with 8 axes; 1e4 gave
9-11 on every run; 1e3 about the same, 1e8 up to 26."""


class DirectForm:
    """The Clarabel data of a :class:`~ccmc.problem.StepProblem`: built once, refreshed from each load."""

    def __init__(self, fused: StepProblem, scale: float = DIRECT_SCALE) -> None:
        self.fused = fused
        self.scale = scale
        """The objective's scale in Clarabel's data (:data:`DIRECT_SCALE`)."""
        n = fused.n
        m = fused.m
        self._up = np.flatnonzero(fused.bounded_upper).astype(np.int64)
        self._lo = np.flatnonzero(fused.bounded_lower).astype(np.int64)
        nu, nl = len(self._up), len(self._lo)
        self.nonneg = m + nu + nl
        self.cone_sizes = [len(c.t) + 1 for c in fused.cones]
        rows = self.nonneg + sum(self.cone_sizes)
        # A stored transposed (n, rows), C order: its ravel is A's CSC data over the dense pattern
        self._AT = np.zeros((n, rows))
        self._AT[self._up, m + np.arange(nu)] = 1.0
        self._AT[self._lo, m + nu + np.arange(nl)] = -1.0
        self._GT = self._AT[:, :m]
        self.b = np.zeros(rows)
        self._b_up = self.b[m : m + nu]
        self._b_lo = self.b[m + nu : self.nonneg]
        self._cone_at: list[int] = []
        at = self.nonneg
        for size in self.cone_sizes:
            self._cone_at.append(at)
            at += size
        # pattern: G's and the cones' J rows dense, one entry per box row; CSC data order
        pattern = np.zeros((n, rows), dtype=bool)
        pattern[:, :m] = True
        pattern[self._up, m + np.arange(nu)] = True
        pattern[self._lo, m + nu + np.arange(nl)] = True
        for at, size in zip(self._cone_at, self.cone_sizes, strict=True):
            pattern[:, at + 1 : at + size] = True
        self._pattern = pattern
        self._A_index = np.flatnonzero(pattern.reshape(-1))
        self._P_index = np.array([i * n + j for j in range(n) for i in range(j + 1)], dtype=np.intp)
        self.q = np.zeros(n)
        # the inequality rows as a dense (nonneg, n) matrix, for the polish step
        self._rows = np.zeros((self.nonneg, n))
        self._rows[m + np.arange(nu), self._up] = 1.0
        self._rows[m + nu + np.arange(nl), self._lo] = -1.0
        self._rows_G = self._rows[:m]
        self._rhs = np.zeros(n + self.nonneg)
        if fused.compiled_loops:  # numba's compile (or cache load) now, not in a control step
            self.refresh()
            kkt.polish(
                fused.H,
                self.q,
                self._rows,
                fused.G,
                self.b,
                np.ones(self.nonneg),
                np.zeros(self.nonneg),
                1.0,
                np.empty(n),
            )

    def cones(self) -> list[Any]:
        out: list[Any] = []
        if self.nonneg:
            out.append(clarabel.NonnegativeConeT(self.nonneg))
        out += [clarabel.SecondOrderConeT(k) for k in self.cone_sizes]
        return out

    def refresh(self) -> None:
        """Write the loaded step into the buffers."""
        fz = self.fused
        if fz.compiled_loops:
            _refresh(
                fz.G, fz.h, fz.upper, fz.lower, fz.f, self._up, self._lo, self._AT, self.b, self.q, self.scale
            )
            for at, cone in zip(self._cone_at, fz.cones, strict=True):
                k = len(cone.t)
                np.negative(cone.J.T, out=self._AT[:, at + 1 : at + 1 + k])
                self.b[at] = cone.eps
                np.negative(cone.t, out=self.b[at + 1 : at + 1 + k])
            return
        if fz.m:
            self._GT[:] = fz.G.T
            self.b[: fz.m] = fz.h
        fz.upper.take(self._up, out=self._b_up)
        fz.lower.take(self._lo, out=self._b_lo)
        np.negative(self._b_lo, out=self._b_lo)
        for at, cone in zip(self._cone_at, fz.cones, strict=True):
            k = len(cone.t)
            # s = b - A dq = (eps, J dq - t): A rows (0; -J), b = (eps; -t)
            np.negative(cone.J.T, out=self._AT[:, at + 1 : at + 1 + k])
            self.b[at] = cone.eps
            np.negative(cone.t, out=self.b[at + 1 : at + 1 + k])
        np.multiply(fz.f, self.scale, out=self.q)

    def polish(self, z: list[float], s: list[float]) -> Array | None:
        """The exact optimum on the active set of an interior-point answer, or None.

        Rows whose dual exceeds their slack (``z > s``) are taken as active; the equality-
        constrained QP on them is one KKT solve. Its answer is the exact optimum when it is
        primal feasible (every row within 1e-9) and dual feasible (no multiplier below
        -1e-9 of the largest): the KKT conditions hold. Otherwise None (guess the set again
        with a tighter solve). Only for problems without second-order cones.
        """
        fz = self.fused
        n, N = fz.n, self.nonneg
        zv = np.array(z[:N])
        sv = np.array(s[:N])
        if fz.compiled_loops:
            x = np.empty(n)
            ok = kkt.polish(fz.H, self.q, self._rows, fz.G, self.b, zv, sv, self.scale, x)
            return x if ok else None
        act = np.flatnonzero(zv > sv)
        a = len(act)
        if a > n:
            return None
        if fz.m:
            self._rows_G[:] = fz.G
        K = np.zeros((n + a, n + a))
        K[:n, :n] = fz.H
        K[:n, :n] *= self.scale
        Aa = self._rows.take(act, axis=0)
        K[n:, :n] = Aa
        K[:n, n:] = Aa.T
        rhs = self._rhs[: n + a]
        np.negative(self.q, out=rhs[:n])
        self.b.take(act, out=rhs[n:])
        _, _, sol, info = dgesv(K, rhs)
        if info != 0 or not np.isfinite(sol).all():  # a (nearly) singular KKT system
            return None
        x = sol[:n]
        y = sol[n:]
        if a and y.min() < -1e-9 * max(float(np.abs(y).max()), 1e-300):
            return None
        if N and float((self._rows.dot(x) - self.b[:N]).max()) > 1e-9:
            return None
        return x

    def p_data(self) -> Array:
        return self.fused.H.reshape(-1).take(self._P_index) * self.scale

    def a_data(self) -> Array:
        return self._AT.reshape(-1).take(self._A_index)

    def matrices(self) -> tuple[sp.csc_matrix, Array, sp.csc_matrix, Array]:
        """(P, q, A, b) as Clarabel's constructor takes them (after :meth:`refresh`)."""
        n = self.fused.n
        full = np.ones((n, n))
        P = sp.csc_matrix(np.triu(full))
        P.data[:] = self.p_data()
        A = sp.csc_matrix(self._pattern.T.astype(float))
        A.data[:] = self.a_data()
        return P, self.q.copy(), A, self.b.copy()


@njit(cache=True)
def _refresh(G, h, upper, lower, f, up, lo, AT, b, q, scale):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The direct Clarabel form's rows (``A`` transposed, ``b``) and ``q`` from a loaded step."""
    m, n = G.shape
    for i in range(m):
        for j in range(n):
            AT[j, i] = G[i, j]
        b[i] = h[i]
    nu = up.shape[0]
    for t in range(nu):
        b[m + t] = upper[up[t]]
    for t in range(lo.shape[0]):
        b[m + nu + t] = -lower[lo[t]]
    for j in range(n):
        q[j] = scale * f[j]
