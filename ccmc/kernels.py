"""Compiled loops for the fast path, when numba is installed (``pip install 'ccmc[fast]'``).

:class:`~ccmc.fused.FusedTask` costs about twenty numpy calls a step, each a microsecond or
two of Python overhead on tiny arrays. These functions do the same arithmetic on the same
buffers in loops that numba compiles (cached on disk after the first run), so a step's data
and its checks are two calls:

* :func:`load`: FK of the chain, the frames' poses and body Jacobians, the target vector,
  ``B = R_J J``, ``V = R_T T``, the joint box, ``H = M'M`` and ``f = M'r``;
* :func:`post`: the exact clip into the joint box, every row's slack, the residuals and,
  optionally, the FK of q + dq with each constraint's nonlinear violation.

Without numba, ``AVAILABLE`` is False and the fast path runs its numpy form (same results
to rounding: ``tests/test_kernels.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is not installed
    AVAILABLE = False

    def njit(*args: Any, **kwargs: Any) -> Any:  # type: ignore[no-redef]
        def wrap(fn: Any) -> Any:
            return fn

        return wrap
else:
    AVAILABLE = True

FLOAT_SLOTS = (
    "kin", "moved", "T", "R_J", "R_T", "B", "V", "H", "f", "b_lower", "floor", "cap", "hi_q", "lo_q", "nl_map",
    "nl_mask", "carry", "slack", "e", "qd", "D", "worst", "cvec", "flat", "Bc", "offsets", "base", "res", "sv",
)  # fmt: skip
"""The float buffer of a :class:`~ccmc.fused.FusedTask`, slot by slot (its views have these names)."""
INDEX_SLOTS = (
    "dims", "src", "fgroup", "axis", "origin", "rev", "jgroup", "row_starts", "obj_starts", "active", "term_frame",
    "rank_off", "rank_rows", "rank_idx", "Bc_ptr", "Bc_col",
)  # fmt: skip
"""The index buffer, slot by slot, after its header."""
DIMS = (
    "n", "F", "g", "k", "m", "kc", "nc", "nT", "nJ", "nB", "nV", "K6", "nterms", "nobj", "mag", "q_at", "cmd", "nfree",
)  # fmt: skip
"""The sizes in the index buffer's ``dims`` slot."""
HEADER = 2 * (len(FLOAT_SLOTS) + len(INDEX_SLOTS))
"""The index buffer starts with the offset and size of every float slot, then of every index slot."""

_NF, _NI = len(FLOAT_SLOTS), len(INDEX_SLOTS)
(KIN, MOVED, T_, R_J, R_T, B_, V_, H_, F_, B_LOWER, FLOOR, CAP, HI_Q, LO_Q, NL_MAP, NL_MASK, CARRY, SLACK, E_, QD,
 D_, WORST, CVEC, FLAT, BC, OFFSETS, BASE, RES, SV) = range(_NF)  # fmt: skip
(DIMS_, SRC, FGROUP, AXIS, ORIGIN, REV, JGROUP, ROW_STARTS, OBJ_STARTS, ACTIVE, TERM_FRAME, RANK_OFF, RANK_ROWS,
 RANK_IDX, BC_PTR, BC_COL) = range(_NI)  # fmt: skip
(N, NFRAMES, G, K, M, KC, NC, NT, NJ, NB, NV, K6, NTERMS, NOBJ, MAG, Q_AT, CMD, NFREE) = range(len(DIMS))  # fmt: skip


@njit(cache=True)
def _fk(q, cvec, Bc, flat, g, ptr, col):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Chain.update: c = [1, cos q, sin q, q]; group transforms B c (B's nonzeros: row
    ``r`` holds ``Bc[ptr[r]:ptr[r + 1]]`` at columns ``col[...]``); prefix products."""
    n = q.shape[0]
    cvec[0] = 1.0
    for j in range(n):
        cvec[1 + j] = math.cos(q[j])
        cvec[1 + n + j] = math.sin(q[j])
        cvec[1 + 2 * n + j] = q[j]
    for r in range(ptr.shape[0] - 1):
        acc = 0.0
        for t in range(ptr[r], ptr[r + 1]):
            acc += Bc[t] * cvec[col[t]]
        flat[r] = acc
    for k in range(1, g):
        prev = (g - 2 + k) * 16
        G = (g - 1 - k) * 16
        out = (g - 1 + k) * 16
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for t in range(4):
                    acc += flat[prev + 4 * i + t] * flat[G + 4 * t + j]
                flat[out + 4 * i + j] = acc


@njit(cache=True)
def _poses(flat, src_index, offsets, base_poses, frame_group, poses):  # type: ignore[no-untyped-def]  # pragma: no cover
    F = poses.shape[0]
    for f in range(F):
        if frame_group[f] < 0:
            for i in range(4):
                for j in range(4):
                    poses[f, i, j] = base_poses[f, i, j]
            continue
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for t in range(4):
                    acc += flat[src_index[16 * f + 4 * i + t]] * offsets[f, t, j]
                poses[f, i, j] = acc


@njit(cache=True)
def _jacobians(flat, poses, axis_index, origin_index, revolute, joint_group, frame_group, J):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Body Jacobians [R'((o - p) x a); R'a] (revolute) or [R'a; 0] (prismatic) per frame."""
    F = poses.shape[0]
    n = axis_index.shape[0]
    for f in range(F):
        row = 6 * f
        for j in range(n):
            if frame_group[f] < 0 or joint_group[j] > frame_group[f]:
                for r in range(6):
                    J[row + r, j] = 0.0
                continue
            a0 = flat[axis_index[j, 0]]
            a1 = flat[axis_index[j, 1]]
            a2 = flat[axis_index[j, 2]]
            ax = poses[f, 0, 0] * a0 + poses[f, 1, 0] * a1 + poses[f, 2, 0] * a2
            ay = poses[f, 0, 1] * a0 + poses[f, 1, 1] * a1 + poses[f, 2, 1] * a2
            az = poses[f, 0, 2] * a0 + poses[f, 1, 2] * a1 + poses[f, 2, 2] * a2
            if revolute[j]:
                d0 = flat[origin_index[j, 0]] - poses[f, 0, 3]
                d1 = flat[origin_index[j, 1]] - poses[f, 1, 3]
                d2 = flat[origin_index[j, 2]] - poses[f, 2, 3]
                px = poses[f, 0, 0] * d0 + poses[f, 1, 0] * d1 + poses[f, 2, 0] * d2
                py = poses[f, 0, 1] * d0 + poses[f, 1, 1] * d1 + poses[f, 2, 1] * d2
                pz = poses[f, 0, 2] * d0 + poses[f, 1, 2] * d1 + poses[f, 2, 2] * d2
                J[row, j] = py * az - pz * ay
                J[row + 1, j] = pz * ax - px * az
                J[row + 2, j] = px * ay - py * ax
                J[row + 3, j] = ax
                J[row + 4, j] = ay
                J[row + 5, j] = az
            else:
                J[row, j] = ax
                J[row + 1, j] = ay
                J[row + 2, j] = az
                J[row + 3, j] = 0.0
                J[row + 4, j] = 0.0
                J[row + 5, j] = 0.0


@njit(cache=True)
def _matvec(A, x, out):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    rows, cols = A.shape
    for r in range(rows):
        acc = 0.0
        for c in range(cols):
            a = A[r, c]
            if a != 0.0:
                acc += a * x[c]
        out[r] = acc


@njit(cache=True)
def _rotation_vector(R, out, at):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    wx = R[2, 1] - R[1, 2]
    wy = R[0, 2] - R[2, 0]
    wz = R[1, 0] - R[0, 1]
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    sin = math.sqrt(wx * wx + wy * wy + wz * wz) / 2.0
    angle = math.atan2(sin, cos)
    if angle < 1e-7:
        out[at], out[at + 1], out[at + 2] = 0.5 * wx, 0.5 * wy, 0.5 * wz
        return
    if sin > 1e-3 or cos > 0.0:
        s = angle / (2.0 * sin)
        out[at], out[at + 1], out[at + 2] = wx * s, wy * s, wz * s
        return
    # near pi: the axis from the symmetric part (1 - cos) axis axis^T
    best, kk = -1.0, 0
    for i in range(3):
        d = R[i, i] - cos
        if d > best:
            best, kk = d, i
    norm = math.sqrt(best * (1.0 - cos))
    ax = np.empty(3)
    for i in range(3):
        ax[i] = ((R[i, kk] + R[kk, i]) / 2.0 - (cos if i == kk else 0.0)) / norm
    if ax[0] * wx + ax[1] * wy + ax[2] * wz < 0.0:
        ax = -ax
    out[at], out[at + 1], out[at + 2] = ax[0] * angle, ax[1] * angle, ax[2] * angle


@njit(cache=True)
def _extreme_singular_values(A):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Smallest and largest singular value of a wide matrix (rows <= cols), by one-sided
    Jacobi rotations of its rows: accurate to high relative precision, small ones too."""
    rows, cols = A.shape
    for _ in range(60):
        rotated = False
        for i in range(rows - 1):
            for j in range(i + 1, rows):
                a = b = c = 0.0
                for t in range(cols):
                    a += A[i, t] * A[i, t]
                    b += A[j, t] * A[j, t]
                    c += A[i, t] * A[j, t]
                if c == 0.0 or abs(c) <= 1e-15 * math.sqrt(a * b):
                    continue
                rotated = True
                zeta = (b - a) / (2.0 * c)
                tan = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cos = 1.0 / math.sqrt(1.0 + tan * tan)
                sin = cos * tan
                for t in range(cols):
                    x, y = A[i, t], A[j, t]
                    A[i, t] = cos * x - sin * y
                    A[j, t] = sin * x + cos * y
        if not rotated:
            break
    smin, smax = np.inf, 0.0
    for i in range(rows):
        acc = 0.0
        for t in range(cols):
            acc += A[i, t] * A[i, t]
        v = math.sqrt(acc)
        smin = min(smin, v)
        smax = max(smax, v)
    return smin, smax


def unverifiable(gmax: float, d1: float, n: int, tol: float) -> bool:
    """True when rounding can hide a row's violation: a row's product G_i dq, with G's entries
    known to about 4 (n + 1) ulps of its largest entry ``gmax``, can be off by more than
    ``tol`` for a dq of 1-norm ``d1`` (a huge dq in a direction no objective weighs)."""
    return bool(4.0 * (n + 1) * 2.220446049250313e-16 * gmax * d1 > tol)


_unverifiable = njit(cache=True)(unverifiable)


@njit(cache=True)
def _f(F64, I64, slot):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    at = I64[slot]
    return F64[at : at + I64[_NF + slot]]


@njit(cache=True)
def _i(I64, slot):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    at = I64[2 * _NF + slot]
    return I64[at : at + I64[2 * _NF + _NI + slot]]


@njit(cache=True)
def _chain(F64, I64, dims):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    F = dims[NFRAMES]
    Bc = _f(F64, I64, BC)
    offsets = _f(F64, I64, OFFSETS).reshape(F, 4, 4)
    base = _f(F64, I64, BASE).reshape(F, 4, 4)
    return (
        _f(F64, I64, CVEC), Bc, _f(F64, I64, FLAT), offsets, base, _i(I64, SRC), _i(I64, FGROUP),
        _i(I64, BC_PTR), _i(I64, BC_COL),
    )  # fmt: skip


@njit(cache=True)
def load(q, cmd, F64, I64):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """One step's data (see the module doc). Returns (kinematics finite, q outside its limits)."""
    dims = _i(I64, DIMS_)
    n, F, g, k = dims[N], dims[NFRAMES], dims[G], dims[K]
    nJ, nB, nT = dims[NJ], dims[NB], dims[NT]
    cvec, Bc, flat, offsets, base, src, fgroup, ptr, col = _chain(F64, I64, dims)
    kin = _f(F64, I64, KIN)
    poses = kin[: 16 * F].reshape(F, 4, 4)
    J = kin[16 * F :].reshape(nJ, n)
    _fk(q, cvec, Bc, flat, g, ptr, col)
    _poses(flat, src, offsets, base, fgroup, poses)
    axis = _i(I64, AXIS).reshape(n, 3)
    origin = _i(I64, ORIGIN).reshape(n, 3)
    _jacobians(flat, poses, axis, origin, _i(I64, REV), _i(I64, JGROUP), fgroup, J)
    for i in range(16 * F + 6 * F * n):
        if not math.isfinite(kin[i]):
            return False, False
    T = _f(F64, I64, T_)
    for i in range(6):
        T[i] = cmd[i]
    carry = _f(F64, I64, CARRY).reshape(dims[K6], 6)
    for r in range(dims[K6]):
        acc = 0.0
        for c in range(6):
            acc += carry[r, c] * cmd[c]
        T[6 + r] = acc
    mt = math.sqrt(cmd[0] * cmd[0] + cmd[1] * cmd[1] + cmd[2] * cmd[2])
    mr = math.sqrt(cmd[3] * cmd[3] + cmd[4] * cmd[4] + cmd[5] * cmd[5])
    mag = dims[MAG]
    T[mag] = mt
    T[mag + 1] = mr
    T[mag + 2] = math.sqrt(mt * mt + mr * mr)
    q_at = dims[Q_AT]
    for j in range(n):
        T[q_at + j] = q[j]
    RJ = _f(F64, I64, R_J).reshape(nB, nJ)
    B = _f(F64, I64, B_).reshape(nB, n)
    for r in range(nB):
        for j in range(n):
            B[r, j] = 0.0
        for c in range(nJ):
            a = RJ[r, c]
            if a != 0.0:
                for j in range(n):
                    B[r, j] += a * J[c, j]
    V = _f(F64, I64, V_)
    _matvec(_f(F64, I64, R_T).reshape(dims[NV], nT), T, V)
    floor, cap = _f(F64, I64, FLOOR), _f(F64, I64, CAP)
    outside = False
    for i in range(2 * n):
        v = V[k + i]
        if v < 0.0:
            outside = True
        v = max(v, floor[i])
        V[k + i] = min(v, cap[i])
    lower = _f(F64, I64, B_LOWER)
    for j in range(n):
        lower[j] = -V[k + j]
    H = _f(F64, I64, H_).reshape(n, n)
    f = _f(F64, I64, F_)
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for r in range(k):
                acc += B[r, i] * B[r, j]
            H[i, j] = acc
            H[j, i] = acc
        acc = 0.0
        for r in range(k):
            acc += V[r] * B[r, i]
        f[i] = acc
    return True, outside


@njit(cache=True)
def post(dq, q, F64, I64, d, achieved, tol, nonlinear, singular_tol):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Checks of a solver's dq: clip into ``d``, slack, active rows, residuals, ``achieved``
    (J_c d) and, with ``nonlinear``, FK at q + d, each row term's worst violation and the
    singular-value test of the frames whose bounds the motion breaks.

    Returns (dq finite, smallest general-row slack, number of active rows, singular frame or -1).
    """
    dims = _i(I64, DIMS_)
    n, F, g, k, m = dims[N], dims[NFRAMES], dims[G], dims[K], dims[M]
    for j in range(n):
        if not math.isfinite(dq[j]):
            return False, 0.0, 0, -1
    V = _f(F64, I64, V_)
    lower = _f(F64, I64, B_LOWER)
    hi_q, lo_q = _f(F64, I64, HI_Q), _f(F64, I64, LO_Q)
    for j in range(n):
        d[j] = min(max(dq[j], lower[j]), V[k + n + j])
    for _ in range(4):
        bad = False
        for j in range(n):
            x = q[j] + d[j]
            if x > max(hi_q[j], q[j]):
                d[j] = np.nextafter(d[j], -np.inf)
                bad = True
            elif x < min(lo_q[j], q[j]):
                d[j] = np.nextafter(d[j], np.inf)
                bad = True
        if not bad:
            break
    nJ = dims[NJ]
    kin = _f(F64, I64, KIN)
    J = kin[16 * F :].reshape(nJ, n)
    B = _f(F64, I64, B_).reshape(dims[NB], n)
    s = _f(F64, I64, SLACK)
    active = _i(I64, ACTIVE)
    gmin = np.inf
    count = 0
    gmax = 0.0
    for i in range(2 * n + m):
        acc = 0.0
        for j in range(n):
            acc += B[k + i, j] * d[j]
            if i >= 2 * n:
                gmax = max(gmax, abs(B[k + i, j]))
        v = V[k + i] - acc
        s[i] = v
        if i >= 2 * n and v < gmin:
            gmin = v
        if abs(v) <= tol:
            active[count] = i
            count += 1
    for i in range(k + 2 * n + m, k + 2 * n + m + dims[KC]):  # the cones' rows too
        for j in range(n):
            gmax = max(gmax, abs(B[i, j]))
    d1 = 0.0
    for j in range(n):
        d1 += abs(d[j])
    if _unverifiable(gmax, d1, n, tol):
        return True, -np.inf, -1, -1
    e = _f(F64, I64, E_)
    for i in range(k):
        acc = V[i]
        for j in range(n):
            acc += B[i, j] * d[j]
        e[i] = acc
    res = _f(F64, I64, RES)
    starts = _i(I64, OBJ_STARTS)
    nobj = dims[NOBJ]
    for o in range(nobj):
        end = starts[o + 1] if o + 1 < nobj else k
        acc = 0.0
        for i in range(starts[o], end):
            acc += e[i] * e[i]
        res[o] = math.sqrt(acc)
    c = 6 * dims[CMD]
    for r in range(6):
        acc = 0.0
        for j in range(n):
            acc += J[c + r, j] * d[j]
        achieved[r] = acc
    if not nonlinear:
        return True, gmin, count, -1
    qd = _f(F64, I64, QD)
    for j in range(n):
        qd[j] = q[j] + d[j]
    cvec, Bc, flat, offsets, base, src, fgroup, ptr, col = _chain(F64, I64, dims)
    poses = kin[: 16 * F].reshape(F, 4, 4)
    moved = _f(F64, I64, MOVED).reshape(F, 4, 4)
    _fk(qd, cvec, Bc, flat, g, ptr, col)
    _poses(flat, src, offsets, base, fgroup, moved)
    D = _f(F64, I64, D_)
    rel = np.empty((3, 3))
    for fr in range(F):
        for i in range(3):
            acc = 0.0
            for t in range(3):
                acc += poses[fr, t, i] * (moved[fr, t, 3] - poses[fr, t, 3])
            D[6 * fr + i] = acc
            for j in range(3):
                acc = 0.0
                for t in range(3):
                    acc += poses[fr, t, i] * moved[fr, t, j]
                rel[i, j] = acc
        _rotation_vector(rel, D, 6 * fr + 3)
    worst = _f(F64, I64, WORST)
    row_starts = _i(I64, ROW_STARTS)
    nterms = dims[NTERMS]
    nl_map = _f(F64, I64, NL_MAP).reshape(m, 6 * F)
    nl_mask = _f(F64, I64, NL_MASK)
    for t in range(nterms):
        end = row_starts[t + 1] if t + 1 < nterms else m
        w = -np.inf
        for i in range(row_starts[t], end):
            acc = 0.0
            for c2 in range(6 * F):
                acc += nl_map[i, c2] * D[c2]
            v = acc - V[k + 2 * n + i] + nl_mask[i]
            if v > w:
                w = v
        worst[t] = w
    if singular_tol <= 0.0:
        return True, gmin, count, -1
    term_frame = _i(I64, TERM_FRAME)
    rank_off, rank_rows, rank_idx = _i(I64, RANK_OFF), _i(I64, RANK_ROWS), _i(I64, RANK_IDX)
    nfree = dims[NFREE]
    sv = _f(F64, I64, SV)
    checked = np.zeros(F, dtype=np.bool_)
    for t in range(nterms):
        fr = term_frame[t]
        if fr < 0 or worst[t] <= tol or checked[fr]:
            continue
        checked[fr] = True
        rows = rank_rows[fr]
        A = np.empty((rows, nfree))
        Jf = J[6 * fr : 6 * fr + 6].ravel()
        at = rank_off[fr]
        for i in range(rows):
            for j in range(nfree):
                A[i, j] = Jf[rank_idx[at + i * nfree + j]]
        smin, smax = _extreme_singular_values(A)
        sv[0] = smin
        sv[1] = smax
        if smin <= singular_tol * max(1.0, smax):
            return True, gmin, count, fr
    return True, gmin, count, -1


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
def direct_refresh(G, h, upper, lower, f, up, lo, AT, b, q, scale):  # type: ignore[no-untyped-def]  # pragma: no cover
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
