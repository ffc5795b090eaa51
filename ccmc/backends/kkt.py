"""KKT solves on a guessed active set: the backends' exact answers (compiled with ``ccmc[fast]``).

An interior-point or active-set answer names the rows that bind; the QP with those rows as
equalities is one KKT system, whose solution is the exact optimum when the KKT conditions hold
(every row within 1e-9, no multiplier below -1e-9 of the largest). The Clarabel backend polishes
its quick solve so (:func:`polish`); the DAQP backend first tries the last step's active rows
(:func:`active_set`). Gaussian elimination with partial pivoting, in loops numba compiles.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ccmc.jit import njit
from ccmc.kernels import B_, DIMS_, F_, H_, NB, V_, K, M, N, _f, _i


@njit(cache=True)
def polish(H, q, rows, G, b, z, s, scale, x):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The direct Clarabel form's polish (see :meth:`DirectForm.polish`): the KKT system of
    ``min 1/2 x' (scale H) x + q'x`` on the guessed active rows as equalities, solved by
    Gaussian elimination with partial pivoting. True (and ``x`` set) when the answer is
    primal feasible to 1e-9 and no multiplier is below -1e-9 of the largest.

    Guesses: rows with ``z > s`` whose dual is above 1e-6 of the largest (a nearly
    converged answer leaves tiny duals on rows that are not active), then all with ``z > s``.
    """
    m = G.shape[0]
    n = q.shape[0]
    for i in range(m):
        for j in range(n):
            rows[i, j] = G[i, j]
    zmax = 0.0
    for i in range(z.shape[0]):
        zmax = max(zmax, z[i])
    if _polish_on(H, q, rows, b, z, s, scale, x, 1e-6 * zmax):
        return True
    return _polish_on(H, q, rows, b, z, s, scale, x, 0.0)


@njit(cache=True)
def _polish_on(H, q, rows, b, z, s, scale, x, floor):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """KKT solves from the guess ``z > s, z > floor``, then up to 4 corrections."""
    N = rows.shape[0]
    active = np.zeros(N, dtype=np.bool_)
    for i in range(N):
        active[i] = z[i] > s[i] and z[i] > floor
    return _refine(H, q, rows, b, scale, active, x, 5)


@njit(cache=True)
def _refine(H, q, rows, b, scale, active, x, rounds):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """KKT solves on the ``active`` rows, each round adding the most violated row or dropping
    the most negative multiplier (``active`` updated). True (``x`` set) when a solve satisfies
    the KKT conditions: every row within 1e-9, no multiplier below -1e-9 of the largest."""
    n = q.shape[0]
    N = rows.shape[0]
    act = np.empty(N, dtype=np.int64)
    for _ in range(rounds):
        a = 0
        for i in range(N):
            if active[i]:
                act[a] = i
                a += 1
        if a > n:
            return False
        sol = _kkt(H, q, rows, b, act, a, scale)
        if sol.shape[0] == 0:
            return False
        ymax = 0.0
        for t in range(a):
            ymax = max(ymax, abs(sol[n + t]))
        worst_y, drop = -1e-9 * ymax, -1
        for t in range(a):
            if sol[n + t] < worst_y:
                worst_y, drop = sol[n + t], act[t]
        worst_v, add = 1e-9, -1
        for i in range(N):
            acc = 0.0
            for j in range(n):
                acc += rows[i, j] * sol[j]
            if not acc - b[i] <= worst_v:
                if not math.isfinite(acc):
                    return False
                worst_v, add = acc - b[i], i
        if drop < 0 and add < 0:
            for j in range(n):
                x[j] = sol[j]
            return True
        if add >= 0:
            active[add] = True
        else:
            active[drop] = False
    return False


@njit(cache=True)
def _kkt(H, q, rows, b, act, a, scale):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """[scale H, A'; A, 0] [x; y] = [-q; b_A] by Gaussian elimination with partial pivoting
    (an empty array if singular)."""
    n = q.shape[0]
    size = n + a
    K = np.zeros((size, size + 1))
    for i in range(n):
        for j in range(n):
            K[i, j] = scale * H[i, j]
        K[i, size] = -q[i]
    for t in range(a):
        r = act[t]
        for j in range(n):
            K[n + t, j] = rows[r, j]
            K[j, n + t] = rows[r, j]
        K[n + t, size] = b[r]
    for c in range(size):
        p = c
        best = abs(K[c, c])
        for r in range(c + 1, size):
            if abs(K[r, c]) > best:
                best, p = abs(K[r, c]), r
        if best == 0.0 or not math.isfinite(best):
            return np.empty(0)
        if p != c:
            for j in range(c, size + 1):
                K[c, j], K[p, j] = K[p, j], K[c, j]
        for r in range(c + 1, size):
            factor = K[r, c] / K[c, c]
            if factor != 0.0:
                for j in range(c, size + 1):
                    K[r, j] -= factor * K[c, j]
    sol = np.empty(size)
    for r in range(size - 1, -1, -1):
        acc = K[r, size]
        for j in range(r + 1, size):
            acc -= K[r, j] * sol[j]
        sol[r] = acc / K[r, r]
    return sol


@njit(cache=True)
def active_set(F64, I64, active, x):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The loaded QP ``min 1/2 dq'H dq + f'dq  s.t.  A dq <= h`` (the box and general rows)
    from the last step's active rows: KKT solves, adding the most violated row or dropping
    the most negative multiplier, at most 8 times. True (``x`` set, ``active`` updated)
    only when the answer satisfies the KKT conditions: every row within 1e-9 and no
    multiplier below -1e-9 of the largest, with H positive definite (a unique optimum).
    False otherwise: the caller solves it another way."""
    dims = _i(I64, DIMS_)
    n, k, m = dims[N], dims[K], dims[M]
    H = _f(F64, I64, H_).reshape(n, n)
    f = _f(F64, I64, F_)
    B = _f(F64, I64, B_).reshape(dims[NB], n)
    V = _f(F64, I64, V_)
    rows = B[k : k + 2 * n + m]
    b = V[k : k + 2 * n + m]
    L = np.zeros((n, n))  # Cholesky: H positive definite, else no unique optimum to certify
    for j in range(n):
        acc = H[j, j]
        for t in range(j):
            acc -= L[j, t] * L[j, t]
        if not acc > 1e-300:
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = H[i, j]
            for t in range(j):
                acc -= L[i, t] * L[j, t]
            L[i, j] = acc / L[j, j]
    scale = 1.0 / max(H.max(), 1e-300)  # a KKT matrix of order-one entries
    q = np.empty(n)
    for j in range(n):
        q[j] = scale * f[j]
    return _refine(H, q, rows, b, scale, active, x, 8)


class WarmStart:
    """A backend's first try each step: the last step's active rows (and cones), KKT-refined.

    Without cones, :func:`active_set`; with cones, :func:`cone_active_set` (Newton on the KKT
    conditions with the active cones as equalities). The answer is the exact optimum when it is
    taken (the KKT conditions hold and H is positive definite); a backend that solved a step
    another way :meth:`remember` s that answer's active rows and cones for the next step. On the
    compiled loops only.
    """

    def __init__(self) -> None:
        self._problem: object = None
        self.taken = 0
        """Steps the warm start answered."""

    def _setup(self, p: Any) -> None:
        if self._problem is p:
            return
        self._problem = p
        lay = p.layout
        n, m = p.n, p.m
        size = 2 * n + m
        self._mask = np.zeros(size, dtype=np.bool_)
        self._rows, self._b = p.A_all[:size], p.h_all[:size]
        at = lay.k + 2 * n + lay.mg + lay.mb
        self._Jc, self._tc = p.B[at : at + lay.kc], p.V[at : at + lay.kc]
        self._eps = p.V[lay.nB : lay.nB + lay.nc]
        self._starts = np.cumsum([0] + [r.b.stop - r.b.start for r in lay.cones]).astype(np.int64)
        self._on = np.zeros(lay.nc, dtype=np.bool_)
        self._nu = np.zeros(lay.nc)
        self._x = np.zeros(n)

    def solve(self, problem: Any) -> np.ndarray | None:
        """The exact optimum from the last active rows and cones, or None (solve it another way)."""
        if not problem.compiled_loops:
            return None
        self._setup(problem)
        x = np.empty(problem.n)
        if not problem.cones:
            if active_set(problem._F64, problem._I64, self._mask, x):
                self.taken += 1
                return x
        else:
            x[:] = self._x
            ok = cone_active_set(
                problem.H, problem.f, self._rows, self._b, self._Jc, self._tc, self._eps, self._starts,
                self._mask, self._on, x, self._nu,
            )  # fmt: skip
            if ok and np.isfinite(x).all():
                self._x[:] = x
                self.taken += 1
                return x
        self._mask[:] = False
        self._on[:] = False
        return None

    def remember(self, problem: Any, x: np.ndarray) -> None:
        """Take the rows ``x`` meets with equality (to 1e-9), and the cones on their boundary
        (to 1e-7), as the next step's guess."""
        if not problem.compiled_loops:
            return
        self._setup(problem)
        slack = self._b - self._rows.dot(x)
        np.less_equal(np.abs(slack), 1e-9, out=self._mask)
        self._x[:] = x
        for k in range(len(self._on)):
            e = self._Jc[self._starts[k] : self._starts[k + 1]].dot(x) - self._tc[self._starts[k] : self._starts[k + 1]]
            self._on[k] = abs(float(np.sqrt(e.dot(e))) - float(self._eps[k])) <= 1e-7
            self._nu[k] = 0.0


@njit(cache=True)
def _positive_definite(H):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """True when H (n, n) has a Cholesky factor: a unique optimum to certify."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        acc = H[j, j]
        for t in range(j):
            acc -= L[j, t] * L[j, t]
        if not acc > 1e-300:
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = H[i, j]
            for t in range(j):
                acc -= L[i, t] * L[j, t]
            L[i, j] = acc / L[j, j]
    return True


@njit(cache=True)
def _solve_dense(K, rhs):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """K x = rhs by Gaussian elimination with partial pivoting (K, rhs overwritten); an empty
    array if K is singular."""
    size = K.shape[0]
    for c in range(size):
        p = c
        best = abs(K[c, c])
        for r in range(c + 1, size):
            if abs(K[r, c]) > best:
                best, p = abs(K[r, c]), r
        if best == 0.0 or not math.isfinite(best):
            return np.empty(0)
        if p != c:
            for j in range(c, size):
                K[c, j], K[p, j] = K[p, j], K[c, j]
            rhs[c], rhs[p] = rhs[p], rhs[c]
        for r in range(c + 1, size):
            factor = K[r, c] / K[c, c]
            if factor != 0.0:
                for j in range(c, size):
                    K[r, j] -= factor * K[c, j]
                rhs[r] -= factor * rhs[c]
    sol = np.empty(size)
    for r in range(size - 1, -1, -1):
        acc = rhs[r]
        for j in range(r + 1, size):
            acc -= K[r, j] * sol[j]
        sol[r] = acc / K[r, r]
    return sol


@njit(cache=True)
def _newton(H, q, scale, rows, b, act, a, Jc, tc, eps, starts, on, c, x, nu, y):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The KKT point of ``min scale (1/2 x'Hx) + q'x`` with the ``a`` rows ``act`` and the ``c``
    cones ``on`` as equalities (``1/2 (|J x - t|^2 - eps^2) = 0``): Newton from ``x``, ``nu``
    (updated; ``y`` gets the rows' multipliers). False if it does not converge: to a step of
    1e-12 of max(1, |x|) within 40 iterations."""
    n = q.shape[0]
    size = n + a + c
    for _ in range(40):
        K = np.zeros((size, size))
        rhs = np.zeros(size)
        for i in range(n):
            for j in range(n):
                K[i, j] = scale * H[i, j]
            acc = q[i]
            for j in range(n):
                acc += scale * H[i, j] * x[j]
            rhs[i] = -acc
        for t in range(a):
            r = act[t]
            acc = 0.0
            for j in range(n):
                K[n + t, j] = rows[r, j]
                K[j, n + t] = rows[r, j]
                acc += rows[r, j] * x[j]
            rhs[n + t] = b[r] - acc
        residual = 0.0
        for s in range(c):
            k = on[s]
            lo, hi = starts[k], starts[k + 1]
            g = np.zeros(n)
            norm2 = 0.0
            for i in range(lo, hi):
                ri = -tc[i]
                for j in range(n):
                    ri += Jc[i, j] * x[j]
                norm2 += ri * ri
                for j in range(n):
                    g[j] += Jc[i, j] * ri
            for i in range(lo, hi):  # nu J'J, the curvature the cone adds
                for j1 in range(n):
                    v = nu[k] * Jc[i, j1]
                    if v != 0.0:
                        for j2 in range(n):
                            K[j1, j2] += v * Jc[i, j2]
            for j in range(n):
                K[j, n + a + s] = g[j]
                K[n + a + s, j] = g[j]
                rhs[j] -= nu[k] * g[j]
            rhs[n + a + s] = -0.5 * (norm2 - eps[k] * eps[k])
            residual = max(residual, abs(rhs[n + a + s]))
        sol = _solve_dense(K, rhs)
        if sol.shape[0] == 0:
            return False
        step = 0.0
        size_x = 1.0
        for j in range(n):
            x[j] += sol[j]
            step = max(step, abs(sol[j]))
            size_x = max(size_x, abs(x[j]))
        for t in range(a):
            y[t] = sol[n + t]
        for s in range(c):
            nu[on[s]] += sol[n + a + s]
        if c == 0 or step <= 1e-12 * size_x:  # quadratic convergence ends at the roundoff floor,
            return True  # about 1e-13 on the passive wrist (KKT condition number 2e9)
    return False


@njit(cache=True)
def cone_active_set(H, f, rows, b, Jc, tc, eps, starts, active, on, x, nu):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``min 1/2 x'Hx + f'x  s.t.  rows x <= b,  |J_c x - t_c| <= eps_c`` (each cone c) from a
    guessed active set of rows (``active``) and cones (``on``), starting from ``x`` and the
    cones' multipliers ``nu`` (all updated): Newton on the KKT conditions with the active
    cones as equalities, then adding the most violated row or cone, or dropping the most
    negative multiplier, at most 10 times. True only when the answer satisfies the KKT
    conditions (every row and cone within 1e-9, no multiplier below -1e-9 of the largest) and
    H is positive definite (a unique optimum)."""
    n = f.shape[0]
    N = rows.shape[0]
    nc = eps.shape[0]
    if not _positive_definite(H):
        return False
    hmax = 0.0
    for i in range(n):
        for j in range(n):
            hmax = max(hmax, abs(H[i, j]))
    scale = 1.0 / max(hmax, 1e-300)  # a KKT matrix of order-one entries
    q = np.empty(n)
    for j in range(n):
        q[j] = scale * f[j]
    act = np.empty(N, dtype=np.int64)
    cs = np.empty(nc, dtype=np.int64)
    y = np.empty(N)
    for k in range(nc):
        if not on[k]:
            nu[k] = 0.0
    for _ in range(10):
        a = 0
        for i in range(N):
            if active[i]:
                act[a] = i
                a += 1
        c = 0
        for k in range(nc):
            if on[k]:
                cs[c] = k
                c += 1
        if a + c > n:
            return False
        if not _newton(H, q, scale, rows, b, act, a, Jc, tc, eps, starts, cs, c, x, nu, y):
            return False
        big = 0.0
        for t in range(a):
            big = max(big, abs(y[t]))
        for s in range(c):
            big = max(big, abs(nu[cs[s]]))
        worst, drop_row, drop_cone = -1e-9 * big, -1, -1
        for t in range(a):
            if y[t] < worst:
                worst, drop_row, drop_cone = y[t], act[t], -1
        for s in range(c):
            if nu[cs[s]] < worst:
                worst, drop_row, drop_cone = nu[cs[s]], -1, cs[s]
        over, add_row, add_cone = 1e-9, -1, -1
        for i in range(N):
            acc = 0.0
            for j in range(n):
                acc += rows[i, j] * x[j]
            if not acc - b[i] <= over:
                if not math.isfinite(acc):
                    return False
                over, add_row, add_cone = acc - b[i], i, -1
        for k in range(nc):
            norm2 = 0.0
            for i in range(starts[k], starts[k + 1]):
                ri = -tc[i]
                for j in range(n):
                    ri += Jc[i, j] * x[j]
                norm2 += ri * ri
            v = math.sqrt(norm2) - eps[k]
            if not v <= over:
                over, add_row, add_cone = v, -1, k
        if drop_row < 0 and drop_cone < 0 and add_row < 0 and add_cone < 0:
            return True
        if add_row >= 0:
            active[add_row] = True
        elif add_cone >= 0:
            on[add_cone] = True
        elif drop_row >= 0:
            active[drop_row] = False
        else:
            on[drop_cone] = False
            nu[drop_cone] = 0.0
    return False
