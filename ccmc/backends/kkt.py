"""KKT solves on a guessed active set: the backends' exact answers (compiled with ``ccmc[fast]``).

An interior-point or active-set answer names the rows that bind; the QP with those rows as
equalities is one KKT system, whose solution is the exact optimum when the KKT conditions hold
(every row within 1e-9, no multiplier below -1e-9 of the largest). The Clarabel backend polishes
its quick solve so (:func:`polish`); the DAQP backend first tries the last step's active rows
(:func:`active_set`). Gaussian elimination with partial pivoting, in loops numba compiles.
"""

from __future__ import annotations

import math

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
