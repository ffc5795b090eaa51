"""The one check of a solver's dq, on the step's stacked problem, for every backend.

:func:`check` reads only the loaded :class:`~ccmc.problem.StepProblem`: the exact clip into the
joint box (``q + dq`` within the limits in floating point), every general row and cone, whether
rounding could hide a violation, the residuals, the active rows, ``J_c dq``, and the FK of
``q + dq`` with each hard constraint's violation by the actual motion (the linearization
error) and the singular-value test of the constrained frames whose bounds that motion breaks.
With the compiled loops (:func:`ccmc.kernels.post`) most of it is one call; the rest, for cones
and step sources, is here. The rows' words come from their terms (:meth:`Term.describe`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg.lapack import dgesdd as _gesdd

from ccmc import kernels
from ccmc.kinematics.transforms import Array, rotation_vector
from ccmc.layout import Rows
from ccmc.limits import MAX_VALUE
from ccmc.problem import StepProblem
from ccmc.terms.base import Violation
from ccmc.terms.rows import FrameRows, StepRows


class Checked(NamedTuple):
    """What :func:`check` found for a solver's dq (a named tuple: built on every step)."""

    dq: Array
    """dq clipped into the joint box (a new array)."""
    slack: Array
    """``h - A dq`` of the merged box (2n), the general rows, then each box row."""
    violated: bool
    """A general row or a cone misses its bound by more than the tolerance."""
    unverifiable: bool
    """dq is so large that rounding can hide a row's violation (:func:`ccmc.kernels.unverifiable`)."""
    residuals: dict[str, float]
    nonlinear: dict[str, float]
    """Per hard constraint, its violation by the actual motion (FK after q + dq; 0 if it holds)."""
    achieved: Array
    """``J_c dq``: the linearized displacement of the command frame."""
    active_rows: list[int] | None
    """Indices (into the rows after the merged box) of the rows within the tolerance, when known."""
    singular: str | None
    """Why the step cannot be verified: a constrained frame is singular while the actual motion
    breaks its bounds (None when not)."""


def singular_values(A: Array) -> Array:
    """Singular values of a small matrix, largest first (LAPACK's dgesdd without the numpy layers)."""
    s, info = _gesdd(A, compute_uv=0)[1::2]
    if info != 0:
        return np.asarray(np.linalg.svd(A, compute_uv=False), dtype=float)
    return np.asarray(s, dtype=float)


def check(
    p: StepProblem, q: Array, dq: Array, tol: float, nonlinear: bool, singular_tol: float | None
) -> Checked | None:
    """Every check of a solver's dq on the loaded problem (see the module doc); None when dq
    is not finite or not of shape (n,)."""
    if dq.shape != (p.n,):
        return None
    lay = p.layout
    if p.compiled_loops:
        d = np.empty(p.n)
        achieved = np.empty(6)
        stol = 0.0 if singular_tol is None else singular_tol
        dq_in = p._dq_in
        dq_in[:] = dq  # an owned contiguous copy (another array layout would make numba compile anew)
        finite, gmin, count, frame = kernels.post(dq_in, p._q_in, p._F64, p._I64, d, achieved, tol, nonlinear, stol)
        if not finite:
            return None
        slack = p._slack
        if count < 0:  # the rows cannot be checked to tol in floating point at this dq
            return Checked(d, slack, True, True, {}, {}, achieved, None, None)
        bad = gmin < -tol or bool(p.cones and any(_cone_over(c, d) > tol for c in p.cones))
        per_objective = dict(zip(p._objective_names, p._res.tolist(), strict=True))
        found: dict[str, float] = {}
        if nonlinear:
            found = _nonlinear(p, q, d, p._D, p._worst.tolist())
        active = p._active[:count].tolist()
        singular = None
        if frame >= 0:
            singular = _singular_text(p, p.frames[frame], float(p._sv[0]), found)
        elif nonlinear and singular_tol is not None and p.cones:  # the kernel tested the general rows' frames
            singular = _singular(p, found, singular_tol, tol, skip_general=True)
        return Checked(d, slack, bad, False, per_objective, found, achieved, active, singular)
    if not np.isfinite(dq).all():
        return None
    d = clip(p, q, dq)
    s = p.h_all - p.A_all.dot(d)
    gmax = max([float(np.abs(p.G).max()) if p.m else 0.0, *(float(np.abs(c.J).max()) for c in p.cones)])
    achieved = p.J[lay.frame_rows(lay.command_frame)].dot(d)
    if kernels.unverifiable(gmax, float(np.abs(d).sum()), p.n, tol) or float(np.abs(d).max()) > MAX_VALUE:
        return Checked(d, s, True, True, {}, {}, achieved, None, None)
    n = p.n
    bad = bool(p.m and s[2 * n : 2 * n + p.m].min() < -tol) or any(_cone_over(c, d) > tol for c in p.cones)
    found = {}
    if nonlinear:
        D = displacements(p, q + d)
        over = p._nl_map.dot(D) - p.h + p._nl_mask
        worst = [float(over[r.b.start - lay.k - 2 * n : r.b.stop - lay.k - 2 * n].max()) for r in lay.general]
        found = _nonlinear(p, q, d, D, worst)
    singular = _singular(p, found, singular_tol, tol) if nonlinear and singular_tol is not None else None
    return Checked(d, s, bad, False, residuals(p, d), found, achieved, None, singular)


def clip(p: StepProblem, q: Array, dq: Array) -> Array:
    """dq clipped into the joint box, exactly: q + dq stays within the limits in floating point
    (a joint that starts outside may stay where it is)."""
    d = np.minimum(np.maximum(dq, p.lower), p.upper)
    hi = np.maximum(p._hi_q, q)
    lo = np.minimum(p._lo_q, q)
    for _ in range(4):
        qd = q + d
        if min((qd - lo).min(), (hi - qd).min()) >= 0.0:
            break
        d = np.where(qd > hi, np.nextafter(d, -np.inf), d)
        d = np.where(qd < lo, np.nextafter(d, np.inf), d)
    return d


def residuals(p: StepProblem, d: Array) -> dict[str, float]:
    """Per objective, the weighted residual norm ``||M dq + r||`` of its rows."""
    e = p.M.dot(d) + p.r
    return {r.term.name: math.sqrt(float(e[r.b].dot(e[r.b]))) for r in p.layout.objective}


def displacements(p: StepProblem, qd: Array) -> Array:
    """Stacked 6-vectors [p; rotation vector] of each task frame's motion from q to ``qd``, in
    the frame's coordinates at q (FK at ``qd``, on the problem's own chain)."""
    p.chain.update(qd)
    p.stack.place_poses(p._moved)
    before, after = p.poses, p._moved
    F = len(before)
    R0T = before[:, :3, :3].transpose(0, 2, 1)
    rel = np.matmul(R0T, after[:, :3, :]).tolist()  # [R0'R1 | R0'p1]
    shift = np.matmul(R0T, before[:, :3, 3:]).tolist()  # R0'p0
    out = np.empty(6 * F)
    for i in range(F):
        r, t = rel[i], shift[i]
        out[6 * i : 6 * i + 6] = (r[0][3] - t[0][0], r[1][3] - t[1][0], r[2][3] - t[2][0], *_rotation_vector(r))
    return out


def _rotation_vector(r: list[list[float]]) -> tuple[float, float, float]:
    """:func:`~ccmc.kinematics.transforms.rotation_vector` on a 3x4 nested list, in floats."""
    wx, wy, wz = r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]
    cos = (r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0
    sin = math.sqrt(wx * wx + wy * wy + wz * wz) / 2.0
    angle = math.atan2(sin, cos)
    if angle < 1e-7:
        return 0.5 * wx, 0.5 * wy, 0.5 * wz
    if sin > 1e-3 or cos > 0.0:
        k = angle / (2.0 * sin)
        return wx * k, wy * k, wz * k
    v = rotation_vector(np.array([row[:3] for row in r]))
    return float(v[0]), float(v[1]), float(v[2])


def _cone_over(cone: object, d: Array) -> float:
    e = cone.J.dot(d) - cone.t  # type: ignore[attr-defined]
    return math.sqrt(float(e.dot(e))) - cone.eps  # type: ignore[attr-defined]


def _source_error(p: StepProblem, rows: Rows, D: Array) -> Array:
    """The source's error after the actual motion, ``e`` (d), from the frames' displacements."""
    src = p.layout.blocks[rows.index].source
    i = p.layout._frame_index.get(src.frame)
    disp = D[6 * i : 6 * i + 6] if i is not None else np.zeros(6)
    if isinstance(src, StepRows):
        return src.actual_error(disp)
    assert isinstance(src, FrameRows)
    return disp[src.dofs] - p.T.take(p.target_columns[rows.index])


def _nonlinear(p: StepProblem, q: Array, d: Array, D: Array, worst: list[float]) -> dict[str, float]:
    """Per hard constraint, how far FK at q + d violates it (0 where it holds). ``worst``: each
    general block's largest row excess from its frame rows' coefficients (-inf for step rows)."""
    out = p._nonlinear_zero.copy()
    for name, w in zip(p._general_names, worst, strict=True):
        if w > 0.0:
            out[name] = w
    for rows in p._nonlinear_python:  # step sources' rows and cones: from their actual error
        w = _excess(p, rows, _source_error(p, rows, D))
        if w > 0.0:
            out[rows.term.name] = w
    return out


def _excess(p: StepProblem, rows: Rows, e: Array) -> float:
    """The largest excess of ``C e`` over the bound the actual motion is checked against."""
    blk = p.layout.blocks[rows.index]
    custom = rows.term.actual_violation(e)
    if custom is not None:
        return custom
    Ce = blk.C.dot(e)
    if blk.stack == "cone":
        bound = float(blk.check[0]) if blk.check is not None else float(p.V[rows.eps])
        return max(0.0, math.sqrt(float(Ce.dot(Ce))) - bound)
    beta = np.asarray(blk.check) if blk.check is not None else bounds(p, rows)
    return max(0.0, float((Ce - beta).max()))


def bounds(p: StepProblem, rows: Rows) -> Array:
    """The rows' bounds beta this step (inequality rows: ``V - C t``; a cone: its eps)."""
    if rows.stack == "cone":
        return np.array([p.V[rows.eps]])
    return p.V[rows.v] - _target_part(p, rows)


def _target_part(p: StepProblem, rows: Rows) -> Array:
    """``C t`` of the rows (what V holds besides the bounds)."""
    C: Array = p.layout.blocks[rows.index].C
    return C.dot(p.T.take(p.target_columns[rows.index]))


def row_values(p: StepProblem, rows: Rows, dq: Array) -> tuple[Array, Array]:
    """(value, beta) of each row at ``dq``: ``(C e)[row]`` and its bound (a cone: ``||C e||``
    and eps): what a term's :meth:`~ccmc.terms.base.Term.describe` words."""
    ct = _target_part(p, rows)
    if rows.stack == "cone":
        e = p.B[rows.b].dot(dq) - p.V[rows.v]
        return np.array([math.sqrt(float(e.dot(e)))]), np.array([p.V[rows.eps]])
    return p.B[rows.b].dot(dq) - ct, p.V[rows.v] - ct


def violations(p: StepProblem, q: Array, dq: Array, tol: float) -> list[Violation]:
    """Every general row and cone that ``dq`` violates by more than ``tol``, in words."""
    out: list[Violation] = []
    for rows in (*p.layout.general, *p.layout.box, *p.layout.cones):
        value, beta = row_values(p, rows, dq)
        over = value - beta
        for r in np.flatnonzero(over > tol):
            blk = p.layout.blocks[rows.index]
            name = blk.names[r]
            detail = rows.term.describe(int(r), float(value[r]), float(beta[r]), q, dq)
            out.append(Violation(name, float(over[r]), detail))
    return out


def margins(p: StepProblem, dq: Array) -> dict[str, float]:
    """Per hard constraint (by term name), the smallest slack ``beta - value`` of its rows at
    ``dq`` (mm or rad, linearized; negative: violated): how close the step comes to each bound."""
    out: dict[str, float] = {}
    for rows in (*p.layout.general, *p.layout.box, *p.layout.cones):
        value, beta = row_values(p, rows, dq)
        if len(value):
            name = rows.term.name
            out[name] = min(out.get(name, math.inf), float((beta - value).min()))
    return out


def active_names(p: StepProblem, checked: Checked, tol: float) -> tuple[str, ...]:
    """Names of the hard-constraint rows within ``tol`` of their bound, in constraint order."""
    lay = p.layout
    n = p.n
    idx = (
        checked.active_rows
        if checked.active_rows is not None
        else (np.flatnonzero(np.abs(checked.slack[2 * n :]) <= tol).tolist())
    )
    names, rank = lay.row_names, lay.row_rank
    if not p.cones:
        if len(idx) > 1:
            idx = sorted(idx, key=rank.__getitem__)
        return tuple([names[i] for i in idx])
    found = [(rank[i], names[i]) for i in idx]
    found += [(c.rank, c.name) for c in p.cones if abs(_cone_over(c, checked.dq)) <= tol]
    found.sort()
    return tuple(name for _, name in found)


def _singular(
    p: StepProblem, nonlinear: dict[str, float], singular_tol: float | None, tol: float, skip_general: bool = False
) -> str | None:
    """A frame whose constrained rows lose rank on the free joints while the actual motion
    breaks one of its constraints (the linear model misses motion there), or None. A singular
    frame whose constraints hold (a mechanical RCM, say) is fine. ``skip_general``: the
    compiled loops have tested the general rows' frames."""
    if singular_tol is None or not nonlinear:
        return None
    lay = p.layout
    rank: dict[str, Any] = p._rank_index
    groups = (lay.cones,) if skip_general else (lay.general, lay.cones)
    for group in groups:
        for rows in group:
            frame = lay.blocks[rows.index].source.frame
            if nonlinear.get(rows.term.name, 0.0) <= tol or frame not in rank:
                continue
            sv = singular_values(p.J[lay.frame_rows(frame)].take(rank[frame]))
            if sv[-1] <= singular_tol * max(1.0, float(sv[0])):
                return _singular_text(p, frame, float(sv[-1]), nonlinear)
    return None


def _singular_text(p: StepProblem, frame: str, smallest: float, nonlinear: dict[str, float]) -> str:
    lay = p.layout
    broken = max(
        ((nonlinear.get(r.term.name, 0.0), r.term.name) for r in (*lay.general, *lay.cones)
         if lay.blocks[r.index].source.frame == frame),
        default=(0.0, ""),
    )  # fmt: skip
    return (
        f"frame '{frame}' is singular for its constrained DOF (smallest singular value {smallest:.3g}) "
        f"and the actual motion breaks '{broken[1]}' by {broken[0]:.3g}: the hard constraints cannot be verified"
    )
