"""Compiled loops of a step's data and checks, when numba is installed (``pip install 'ccmc[fast]'``).

:class:`~ccmc.problem.StepProblem` costs about twenty numpy calls a step, each a microsecond
or two of Python overhead on tiny arrays. These functions do the same arithmetic on the same
buffers in loops that numba compiles (cached on disk after the first run):

* :func:`load` = :func:`kinematics` + :func:`assemble`: FK of the chain, the frames' poses and
  body Jacobians (:mod:`ccmc.kinematics.compiled`); the target vector, ``B = R_J J``,
  ``V = R_T T``, the clamped and merged joint box, ``H = M'M`` and ``f = M'r``. Tasks whose
  step sources write rows in Python between the two call them one after the other;
* :func:`post`: the exact clip into the joint box, every row's slack, the residuals and,
  optionally, the FK of q + dq with each general row block's nonlinear violation and the
  singular-value test.

Without numba, ``AVAILABLE`` is False and the problem runs its numpy form (same results to
rounding: ``tests/test_kernels.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ccmc.jit import AVAILABLE, njit
from ccmc.kinematics.compiled import fk as _fk
from ccmc.kinematics.compiled import jacobians as _jacobians
from ccmc.kinematics.compiled import poses as _poses
from ccmc.kinematics.compiled import rotation_vector as _rotation_vector
from ccmc.limits import MAX_VALUE

FLOAT_SLOTS = (
    "kin", "moved", "T", "R_J", "R_T", "B", "V", "H", "f", "b_lower", "floor", "cap", "hi_q", "lo_q", "nl_map",
    "nl_mask", "carry", "slack", "e", "qd", "D", "worst", "cvec", "flat", "Bc", "offsets", "base", "res", "sv",
)  # fmt: skip
"""The float buffer of a :class:`~ccmc.problem.StepProblem`, slot by slot (its views have these names)."""
INDEX_SLOTS = (
    "dims", "src", "fgroup", "axis", "origin", "rev", "jgroup", "row_starts", "obj_starts", "active", "term_frame",
    "rank_off", "rank_rows", "rank_idx", "Bc_ptr", "Bc_col", "box_up", "box_lo",
)  # fmt: skip
"""The index buffer, slot by slot, after its header."""
DIMS = (
    "n", "F", "g", "k", "m", "kc", "nc", "nT", "nJ", "nB", "nV", "K6", "nterms", "nobj", "mag", "q_at", "cmd", "nfree",
    "mb", "bw",
)  # fmt: skip
"""The sizes in the index buffer's ``dims`` slot (``m``: general rows, ``mb``: box rows, ``bw``:
the width of the box tables)."""
HEADER = 2 * (len(FLOAT_SLOTS) + len(INDEX_SLOTS))
"""The index buffer starts with the offset and size of every float slot, then of every index slot."""

_NF, _NI = len(FLOAT_SLOTS), len(INDEX_SLOTS)
(KIN, MOVED, T_, R_J, R_T, B_, V_, H_, F_, B_LOWER, FLOOR, CAP, HI_Q, LO_Q, NL_MAP, NL_MASK, CARRY, SLACK, E_, QD,
 D_, WORST, CVEC, FLAT, BC, OFFSETS, BASE, RES, SV) = range(_NF)  # fmt: skip
(DIMS_, SRC, FGROUP, AXIS, ORIGIN, REV, JGROUP, ROW_STARTS, OBJ_STARTS, ACTIVE, TERM_FRAME, RANK_OFF, RANK_ROWS,
 RANK_IDX, BC_PTR, BC_COL, BOX_UP, BOX_LO) = range(_NI)  # fmt: skip
(N, NFRAMES, G, K, M, KC, NC, NT, NJ, NB, NV, K6, NTERMS, NOBJ, MAG, Q_AT, CMD, NFREE, MB,
 BW) = range(len(DIMS))  # fmt: skip

INFINITY = 1e30
"""An absent bound (DAQP's infinity); the same as :data:`ccmc.layout.INFINITY`."""

__all__ = ["AVAILABLE", "assemble", "kinematics", "load", "post", "unverifiable"]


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
def kinematics(q, F64, I64):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """FK at q: every task frame's pose and body Jacobian. Returns whether they are finite."""
    dims = _i(I64, DIMS_)
    n, F, g = dims[N], dims[NFRAMES], dims[G]
    nJ = dims[NJ]
    cvec, Bc, flat, offsets, base, src, fgroup, ptr, col = _chain(F64, I64, dims)
    kin = _f(F64, I64, KIN)
    poses = kin[: 16 * F].reshape(F, 4, 4)
    J = kin[16 * F :].reshape(nJ, n)
    _fk(q, cvec, Bc, flat, g, ptr, col)
    _poses(flat, src, offsets, base, fgroup, poses)
    axis = _i(I64, AXIS).reshape(n, 3)
    origin = _i(I64, ORIGIN).reshape(n, 3)
    _jacobians(flat, poses, axis, origin, _i(I64, REV), _i(I64, JGROUP), fgroup, J)
    for i in range(16 * F + 6 * F * n):  # noqa: SIM110 (numba compiles loops, not generators)
        if not math.isfinite(kin[i]):
            return False
    return True


@njit(cache=True)
def assemble(q, cmd, F64, I64):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The step's problem from its kinematics: T, B, V, the joint box, H, f. Returns whether a
    limited joint starts outside its limits (a clamped bound below its floor), and whether every
    number of B, V, H and f is finite."""
    dims = _i(I64, DIMS_)
    n, k, mg, mb = dims[N], dims[K], dims[M], dims[MB]
    nJ, nB, nT = dims[NJ], dims[NB], dims[NT]
    kin = _f(F64, I64, KIN)
    J = kin[16 * dims[NFRAMES] :].reshape(nJ, n)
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
    at = k + 2 * n
    for i in range(mg + mb):
        v = V[at + i]
        if v < floor[i]:
            outside = True
            v = floor[i]
        V[at + i] = min(v, cap[i])
    width = dims[BW]
    up = _i(I64, BOX_UP)
    lo = _i(I64, BOX_LO)
    box = at + mg
    lower = _f(F64, I64, B_LOWER)
    for j in range(n):
        vu = INFINITY
        vl = INFINITY
        for t in range(width):
            ru = up[j * width + t]
            if ru >= 0:
                vu = min(vu, V[box + ru])
            rl = lo[j * width + t]
            if rl >= 0:
                vl = min(vl, V[box + rl])
        V[k + n + j] = vu
        V[k + j] = vl
        lower[j] = -vl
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
    finite = True
    for x in (B.ravel(), V, H.ravel(), f):
        for i in range(x.shape[0]):
            if not math.isfinite(x[i]):
                finite = False
    return outside, finite


@njit(cache=True)
def load(q, cmd, F64, I64):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """:func:`kinematics` then :func:`assemble`: (kinematics finite, a joint starts outside,
    the problem's data finite)."""
    if not kinematics(q, F64, I64):
        return False, False, False
    outside, finite = assemble(q, cmd, F64, I64)
    return True, outside, finite


@njit(cache=True)
def post(dq, q, F64, I64, d, achieved, tol, nonlinear, singular_tol):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Checks of a solver's dq: clip into ``d``, slack, active rows, residuals, ``achieved``
    (J_c d) and, with ``nonlinear``, FK at q + d, each general row block's worst violation and
    the singular-value test of the frames whose bounds the motion breaks.

    Returns (dq finite, smallest general-row slack, number of active rows, singular frame or -1);
    active rows are indices into the slack from the general rows on (the merged box rows, the
    first 2n, are not named: each box row is, after them).
    """
    dims = _i(I64, DIMS_)
    n, F, g, k, m, mb = dims[N], dims[NFRAMES], dims[G], dims[K], dims[M], dims[MB]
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
    for i in range(2 * n + m + mb):
        acc = 0.0
        general = 2 * n <= i < 2 * n + m
        for j in range(n):
            acc += B[k + i, j] * d[j]
            if general:
                gmax = max(gmax, abs(B[k + i, j]))
        v = V[k + i] - acc
        s[i] = v
        if general and v < gmin:
            gmin = v
        if i >= 2 * n and abs(v) <= tol:
            active[count] = i - 2 * n
            count += 1
    at = k + 2 * n + m + mb
    for i in range(at, at + dims[KC]):  # the cones' rows too
        for j in range(n):
            gmax = max(gmax, abs(B[i, j]))
    d1 = 0.0
    dmax = 0.0
    for j in range(n):
        d1 += abs(d[j])
        dmax = max(dmax, abs(d[j]))
    if _unverifiable(gmax, d1, n, tol) or dmax > MAX_VALUE:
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
