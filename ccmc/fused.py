"""The controller's fast path: a compiled task's per-step data from two matrix products.

The terms of a compiled task (``ccmc/terms``) each read the step's kinematics and set their
own Parameters: clear, and the reference, but a long run of small numpy calls. Every term
that ccmc fuses is linear in two stacked vectors, so at compile time :class:`FusedTask`
writes all of them as two constant matrices:

* ``J``: the body Jacobians of every task frame (6 rows each), then the identity (joint space);
* ``T``: the command, the command carried into other frames (eq. 14-15), constant targets,
  a 0, a 1, the magnitudes |dx_d[x, y, z]|, |dx_d[rx, ry, rz]|, |dx_d|, then q.

``B = R_J J`` stacks the weighted objective rows ``M = W J_S``, the joint box rows and the
general rows ``G``; ``V = R_T T`` stacks ``r = -W t``, the joint margins (``hi - q``,
``q - lo``, clamped by the locks), ``h`` and the cones' targets and bounds. With one FK
pass for all frames (:class:`~ccmc.kinematics.stack.FrameStack`) and ``H = M'M``,
``f = M'r``, a step's data costs about twenty numpy calls whatever the task. The checks
after the solve (the exact clip into the joint box, every hard row, active rows, residuals,
the FK of q + dq) read the same arrays.

Fused: objectives on a frame or joint space; ``interval``, ``polygon``, ``linear`` and
``norm`` constraints; joint limits and locks; bounds that are constants or relative to the
command (:class:`~ccmc.terms.frame.Bound`). Other terms (Section VI's ``upright`` and
``rcm``) keep the per-term path; :func:`unfused_reason` says why a task is not fused. The
per-term data stays the reference: ``tests/test_fused.py`` checks that both give the same
problem and the same steps.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ccmc import kernels
from ccmc.compiler import CompiledTask
from ccmc.kinematics.chain import Chain
from ccmc.kinematics.stack import FrameStack
from ccmc.kinematics.transforms import Array, frame_map, inverse, rotation_vector
from ccmc.limits import UNBOUNDED
from ccmc.terms import (
    FrameObjective,
    IntervalConstraint,
    JointLimits,
    JointLock,
    LinearConstraint,
    NormConstraint,
    PolygonConstraint,
)
from ccmc.terms.frame import Bound, FrameRows

Index = NDArray[np.intp]

INFINITY = 1e30
"""An absent bound (DAQP's infinity)."""

_ROWS = (IntervalConstraint, PolygonConstraint, LinearConstraint)


class UnfusedError(ValueError):
    """The task has (or has come to have) a term without a fused form; the message says which."""


def unfused_reason(compiled: CompiledTask) -> str:
    """Why the task cannot take the fast path ('' if it can)."""
    for o in compiled.objectives:
        if type(o) is not FrameObjective or type(o.rows) is not FrameRows:
            kind = type(o.rows).__name__ if type(o) is FrameObjective else type(o).__name__
            return f"objective '{o.name}' ({kind}) has no fused form"
    for c in compiled.constraints:
        if type(c) not in (*_ROWS, NormConstraint, JointLimits, JointLock):
            return f"constraint '{c.name}' ({type(c).__name__}) has no fused form"
        rows = getattr(c, "rows", None)
        if rows is not None and type(rows) is not FrameRows:
            return f"constraint '{c.name}' ({type(rows).__name__}) has no fused form"
        for fn in _bounds(c):
            if fn is not None and not isinstance(fn, Bound):
                return f"constraint '{c.name}' has a bound given as a function; only constant and relative bounds fuse"
    return ""


def _bounds(c: Any) -> list[Any]:
    if isinstance(c, IntervalConstraint):
        return [c.upper, c.lower]
    if isinstance(c, PolygonConstraint | NormConstraint):
        return [c.bound]
    return []


class Checked(NamedTuple):
    """What :meth:`FusedTask.after` found for a solver's dq."""

    dq: Array
    """dq clipped into the joint box (a new array)."""
    slack: Array
    """``h - A dq`` of every row: the joint box (lower, upper), then the general rows."""
    violated: bool
    """A general row or a cone misses its bound by more than the tolerance."""
    residuals: dict[str, float]
    nonlinear: dict[str, float]
    achieved: Array
    """``J_c dq``: the linearized displacement of the command frame."""
    active_rows: list[int] | None
    """Indices of the rows within the tolerance (compiled loops), else None."""
    singular: str | None
    """A frame the compiled loops found singular with its bounds broken (``singular_tol``)."""
    unverifiable: bool = False
    """dq is so large that rounding can hide a row's violation (:func:`ccmc.kernels.unverifiable`)."""


class _Cone:
    """A norm constraint's rows: ``||J dq - t|| <= eps`` (views into the stacked arrays)."""

    def __init__(self, term: NormConstraint, J: Array, t: Array, eps: Array, rank: int) -> None:
        self.term = term
        self.J = J
        self.t = t
        self._eps = eps
        self.rank = rank

    @property
    def eps(self) -> float:
        return float(self._eps[0])


class FusedTask:
    """Stacked per-step data of a compiled task (see the module doc); build once, load per step.

    After :meth:`load`: ``H`` (n, n), ``f`` (n) of the objective ``1/2 dq'H dq + f'dq``;
    ``G`` (m, n), ``h`` (m) of the general rows ``G dq <= h``; ``lower`` / ``upper`` (n) the
    joint box (``+-INFINITY`` where unbounded); ``cones``: per norm constraint its ``J``,
    ``t`` and ``eps``. All are views into persistent buffers that each load overwrites.
    """

    def __init__(self, compiled: CompiledTask, compiled_loops: bool = True, chain: Chain | None = None) -> None:
        reason = unfused_reason(compiled)
        if reason:
            raise UnfusedError(reason)
        self.compiled = compiled
        robot = self.robot = compiled.robot
        self.chain = robot.chain.copy() if chain is None else chain
        """This task's own chain (its buffers are not shared with other controllers or threads)."""
        n = self.n = robot.n
        frames = self.frames = compiled.frames
        F = len(frames)
        self._frame_index = {f: i for i, f in enumerate(frames)}
        self.objectives = [o for o in compiled.objectives if isinstance(o, FrameObjective)]
        self.row_terms = [c for c in compiled.constraints if isinstance(c, _ROWS)]
        self.cone_terms = [c for c in compiled.constraints if isinstance(c, NormConstraint)]
        self.box_terms = [c for c in compiled.constraints if isinstance(c, JointLimits | JointLock)]
        self.command_rows = self.frame_rows(compiled.command_frame)
        chain = self.chain
        nT = self._layout_targets()
        k = self.k = sum(len(o.rows.dofs) for o in self.objectives)
        m = self.m = sum(c.m for c in self.row_terms)
        kc = sum(len(c.rows.dofs) for c in self.cone_terms)
        nc = len(self.cone_terms)
        nJ, nB = 6 * F + n, k + 2 * n + m + kc
        nV, g = nB + nc, chain.n_groups
        nt, no = len(self.row_terms), len(self.objectives)
        # every per-step array lives in one float and one index buffer (the compiled loops
        # take those two), as named views; the layout is kernels.FLOAT_SLOTS / INDEX_SLOTS
        sizes = {
            "kin": 16 * F + nJ * n, "moved": 16 * F, "T": nT, "R_J": nB * nJ, "R_T": nV * nT, "B": nB * n,
            "V": nV, "H": n * n, "f": n, "b_lower": n + m, "floor": 2 * n, "cap": 2 * n, "hi_q": n, "lo_q": n,
            "nl_map": m * 6 * F, "nl_mask": m, "carry": len(self._carry_rows) * 6, "slack": m + 2 * n, "e": k,
            "qd": n, "D": 6 * F, "worst": nt, "cvec": 1 + 3 * n, "flat": 32 * g, "Bc": len(chain.group_values),
            "offsets": 16 * F, "base": 16 * F, "res": no, "sv": 2,
        }  # fmt: skip
        rank_total = sum(len(d) * len(np.flatnonzero(~robot.locked)) for d in self._rank_dofs().values())
        isizes = {
            "dims": len(kernels.DIMS), "src": 16 * F, "fgroup": F, "axis": 3 * n, "origin": 3 * n, "rev": n,
            "jgroup": n, "row_starts": nt, "obj_starts": no, "active": m + 2 * n, "term_frame": nt,
            "rank_off": F + 1, "rank_rows": F, "rank_idx": rank_total, "Bc_ptr": 16 * g + 1,
            "Bc_col": len(chain.group_values),
        }  # fmt: skip
        self._F64, fv = _arena(kernels.FLOAT_SLOTS, sizes, float)
        self._I64, iv = _arena(kernels.INDEX_SLOTS, isizes, np.int64, header=True)
        self._fv, self._iv = fv, iv
        # B, V, H, f: every number the solver reads, adjacent in the arena (one finiteness check)
        at_B = _offsets(self._F64, fv, ("B",))[0]
        self._data = self._F64[at_B : at_B + sizes["B"] + sizes["V"] + sizes["H"] + sizes["f"]]
        self._data_zero = np.zeros(len(self._data))
        # poses and Jacobians in one buffer (one finiteness check), then the joint-space rows
        self._kin = fv["kin"]
        self.poses = self._kin[: 16 * F].reshape(F, 4, 4)
        self.J = self._kin[16 * F :].reshape(nJ, n)
        self.J[6 * F :] = np.eye(n)
        self._kin_moving = self._kin[: 16 * F + 6 * F * n]
        self._kin_zero = np.zeros_like(self._kin_moving)
        self.stack = FrameStack(chain, frames, self.poses, self.J[: 6 * F].reshape(F, 6, n))
        self._moved = fv["moved"].reshape(F, 4, 4)
        self.T = fv["T"]
        self._fill_targets()
        # B = R_J J: [M (k) | -I (n) | I (n) | G (m) | cone J (kc)]
        # V = R_T T: [r (k) | lower margins (n) | upper margins (n) | h (m) | cone t (kc) | eps (nc)]
        self.R_J = fv["R_J"].reshape(nB, nJ)
        self.R_T = fv["R_T"].reshape(nV, nT)
        self.B = fv["B"].reshape(nB, n)
        self.V = fv["V"]
        self.M = self.B[:k]
        self.A_all = self.B[k : k + 2 * n + m]
        self.G = self.B[k + 2 * n : k + 2 * n + m]
        self.r = self.V[:k]
        """``-W target``: the objective is ``||M dq + r||^2``."""
        self.h_all = self.V[k : k + 2 * n + m]
        self._box = self.V[k : k + 2 * n]
        self._margin_lo = self.V[k : k + n]
        self.upper = self.V[k + n : k + 2 * n]
        self.h = self.V[k + 2 * n : k + 2 * n + m]
        self._b_upper = self.V[k + n : k + 2 * n + m]  # DAQP's [simple bounds; rows]
        self._b_lower = fv["b_lower"]
        self._b_lower[:] = -INFINITY
        self.lower = self._b_lower[:n]
        self.H = fv["H"].reshape(n, n)
        self.f = fv["f"]
        self._floor, self._cap = fv["floor"], fv["cap"]
        self._hi_q, self._lo_q = fv["hi_q"], fv["lo_q"]
        self._nl_map = fv["nl_map"].reshape(m, 6 * F)
        self._nl_mask = fv["nl_mask"]
        self._carry_map = fv["carry"].reshape(-1, 6)
        self._carry_map[:] = self._carry_rows
        self._slack, self._e, self._qd, self._D = fv["slack"], fv["e"], fv["qd"], fv["D"]
        self._q_in, self._cmd_in, self._dq_in = np.zeros(n), np.zeros(6), np.zeros(n)
        self._worst, self._res, self._sv = fv["worst"], fv["res"], fv["sv"]
        self._active = iv["active"]
        self.cones: list[_Cone] = []
        rank = {id(c): i for i, c in enumerate(compiled.constraints)}
        at_J, at_t, at_eps = k + 2 * n + m, k + 2 * n + m, k + 2 * n + m + kc
        for i, c in enumerate(self.cone_terms):
            d = len(c.rows.dofs)
            eps = self.V[at_eps + i : at_eps + i + 1]
            self.cones.append(_Cone(c, self.B[at_J : at_J + d], self.V[at_t : at_t + d], eps, rank[id(c)]))
            at_J += d
            at_t += d
        self._layout_names(rank)
        self._constraint_names = [c.name for c in compiled.constraints]
        self._objective_names = [o.name for o in self.objectives]
        self._row_term_names = [c.name for c in self.row_terms]
        self._nonlinear_zero = dict.fromkeys(self._constraint_names, 0.0)
        self.compiled_loops = compiled_loops and kernels.AVAILABLE and not self._moving
        """True when :mod:`ccmc.kernels` (numba) runs the step's data and checks."""
        self._fill_kernel_constants(nT, nB, nV, nc, kc)
        self._relayout()
        if self.compiled_loops:
            self._warm_up()

    # -- layout (compile time) -------------------------------------------------------------
    def frame_rows(self, frame: str) -> slice:
        """Rows of ``frame``'s body Jacobian in :attr:`J`."""
        at = 6 * self._frame_index[frame]
        return slice(at, at + 6)

    def _row(self, frame: str, dof: int) -> int:
        return 6 * len(self.frames) + dof if frame == "joints" else 6 * self._frame_index[frame] + dof

    def _layout_targets(self) -> int:
        """T = [command (6) | carried (6 a frame) | constants | 0 | 1 | |v| | |w| | |dx_d| | q (n)].

        Returns the length of T (filled by :meth:`_fill_targets` once it is allocated)."""
        compiled = self.compiled
        mounts = self.robot.chain.mounts
        c = compiled.command_frame
        rows: list[FrameRows] = [o.rows for o in self.objectives]
        rows += [t.rows for t in compiled.constraints if isinstance(t, (*_ROWS, NormConstraint))]
        carried = sorted({r.frame for r in rows if r.target_kind == "carried" and r.frame != c})
        # frames fixed to the command frame's link first: their carried command is one constant map
        fixed = [f for f in carried if mounts[f].segment == mounts[c].segment]
        self._moving = [f for f in carried if f not in fixed]
        self._carried_at = {f: 6 + 6 * i for i, f in enumerate(fixed + self._moving)}
        self._carry_rows = np.zeros((6 * len(fixed), 6))
        for i, f in enumerate(fixed):
            self._carry_rows[6 * i : 6 * i + 6] = frame_map(inverse(mounts[c].offset) @ mounts[f].offset)
        size = 6 + 6 * len(carried)
        self._constants: list[tuple[int, Array]] = []
        self._constant_at: dict[int, int] = {}
        for r in rows:
            if r.target_kind == "constant" and id(r) not in self._constant_at:
                assert r.constant is not None
                self._constant_at[id(r)] = size
                self._constants.append((size, np.asarray(r.constant, dtype=float)))
                size += len(r.constant)
        self.zero, self.one = size, size + 1
        self.magnitude = {"translation": size + 2, "rotation": size + 3, "all": size + 4}
        self.q_at = size + 5
        self._n_fixed = len(fixed)
        return size + 5 + self.n

    def _fill_targets(self) -> None:
        T = self.T
        T[self.one] = 1.0
        for at, x in self._constants:
            T[at : at + len(x)] = x
        self._carry_out = T[6 : 6 + 6 * self._n_fixed]
        at = self.magnitude["translation"]
        self._magnitudes = T[at : at + 3]
        self._q_slot = T[self.q_at :]

    def _warm_up(self) -> None:
        """Run the compiled loops once, so that numba's compile (or cache load) happens here,
        when the controller is built, not in its first control step."""
        q = np.clip(np.zeros(self.n), self.robot.lower, self.robot.upper)
        if kernels.load(q, np.zeros(6), self._F64, self._I64)[0]:
            self._q = q
            kernels.post(np.zeros(self.n), q, self._F64, self._I64, np.empty(self.n), np.empty(6), 1e-6, True, 1e-9)

    def _rank_dofs(self) -> dict[str, Array]:
        """Per Cartesian constraint frame, its constrained DOF whose rank the singular check tests."""
        free = int(np.count_nonzero(~self.robot.locked))
        dofs: dict[str, set[int]] = {}
        for c in self.row_terms:
            if c.frame != "joints" and c.dofs is not None:
                dofs.setdefault(c.frame, set()).update(int(d) for d in c.dofs)
        return {f: np.array(sorted(d)) for f, d in dofs.items() if 0 < len(d) <= free}

    def _fill_kernel_constants(self, nT: int, nB: int, nV: int, nc: int, kc: int) -> None:
        """The chain's constants and the index tables the compiled loops read."""
        chain = self.chain
        stack = self.stack
        fv, iv = self._fv, self._iv
        n, F = self.n, len(self.frames)
        fv["Bc"][:] = chain.group_values  # the chain's group matrix, row by row (CSR)
        iv["Bc_col"][:] = chain.group_columns
        iv["Bc_ptr"][:] = chain.group_rows
        fv["offsets"][:] = stack._offsets.reshape(-1)
        base = fv["base"].reshape(F, 4, 4)
        for i, pose in stack._base:
            base[i] = pose
        iv["src"][:] = stack._src_index
        iv["fgroup"][:] = [chain.frame_group(f) for f in self.frames]
        iv["axis"][:] = chain.axis_index.reshape(-1)
        iv["origin"][:] = chain.origin_index.reshape(-1)
        iv["rev"][:] = chain.revolute
        iv["jgroup"][:] = chain.joint_group
        iv["row_starts"][:] = np.cumsum([0] + [c.m for c in self.row_terms])[:-1]
        iv["obj_starts"][:] = np.cumsum([0] + [len(o.rows.dofs) for o in self.objectives])[:-1]
        self._obj_starts = iv["obj_starts"]
        self._row_starts = iv["row_starts"]
        # singular check: per frame, the flat indices of its constrained rows x free columns
        free = np.flatnonzero(~self.robot.locked)
        rank_dofs = self._rank_dofs()
        at = 0
        for i, f in enumerate(self.frames):
            iv["rank_off"][i] = at
            d = rank_dofs.get(f)
            iv["rank_rows"][i] = 0 if d is None else len(d)
            if d is not None:
                index = (d[:, None] * n + free[None, :]).reshape(-1)
                iv["rank_idx"][at : at + len(index)] = index
                at += len(index)
        iv["rank_off"][F] = at
        at_frame = self._frame_index
        iv["term_frame"][:] = [at_frame[c.frame] if c.frame in rank_dofs else -1 for c in self.row_terms]
        dims = {
            "n": n, "F": F, "g": chain.n_groups, "k": self.k, "m": self.m, "kc": kc, "nc": nc, "nT": nT,
            "nJ": 6 * F + n, "nB": nB, "nV": nV, "K6": 6 * self._n_fixed, "nterms": len(self.row_terms),
            "nobj": len(self.objectives), "mag": self.magnitude["translation"], "q_at": self.q_at,
            "cmd": self._frame_index[self.compiled.command_frame], "nfree": len(free),
        }  # fmt: skip
        iv["dims"][:] = [dims[name] for name in kernels.DIMS]
        FS, IS = kernels.FLOAT_SLOTS, kernels.INDEX_SLOTS
        header = [
            *_offsets(self._F64, fv, FS), *[len(fv[x]) for x in FS],
            *_offsets(self._I64, iv, IS), *[len(iv[x]) for x in IS],
        ]  # fmt: skip
        self._I64[: len(header)] = header

    def _target(self, rows: FrameRows, dof: int) -> int:
        kind = rows.target_kind
        if kind == "zero":
            return self.zero
        if kind == "command" or (kind == "carried" and rows.frame == self.compiled.command_frame):
            return dof
        if kind == "carried":
            return self._carried_at[rows.frame] + dof
        return self._constant_at[id(rows)] + dof

    def _layout_names(self, rank: dict[int, int]) -> None:
        """Row names in the layout of ``A_all`` / ``h_all``, with each row's rank in constraint order."""
        n = self.n
        big = 1 + max([self.m, *[c.m for c in self.box_terms], 1])
        # per joint and side, the original box rows: (rank, name, term, position in the term's index)
        self._box_rows: list[list[tuple[int, str, Any, int]]] = [[] for _ in range(2 * n)]
        for c in self.box_terms:
            kk = len(c.index)
            for p, j in enumerate(c.index):
                self._box_rows[n + int(j)].append((rank[id(c)] * big + p, c.row_names[p], c, p))
                self._box_rows[int(j)].append((rank[id(c)] * big + kk + p, c.row_names[kk + p], c, p))
        names: list[str] = []
        ranks: list[int] = []
        for rows in self._box_rows:
            names.append(rows[0][1] if len(rows) == 1 else "")
            ranks.append(rows[0][0] if rows else -1)
        for term in self.row_terms:
            names += term.row_names
            ranks += [rank[id(term)] * big + i for i in range(term.m)]
        self.all_names = names
        self._rank = ranks
        self._simple_box = all(len(rows) <= 1 for rows in self._box_rows)
        self._cone_big = big
        for cone in self.cones:
            cone.rank = rank[id(cone.term)] * big
        limited = np.zeros(n, dtype=bool)
        for box in self.box_terms:
            if isinstance(box, JointLimits):
                limited[box.index] = True
        self._limited = limited

    def _revisions(self) -> tuple[int, int]:
        """The counts of changes of the terms and of the robot's limits (see ccmc.revision)."""
        return self.compiled.revision.count, self.robot.revision.count

    def _relayout(self) -> None:
        """Fill R_J and R_T from the terms' current weights and bounds and the robot's limits."""
        revision = self._revisions()  # before reading: a change while this runs lays out again
        reason = unfused_reason(self.compiled)
        if reason:
            raise UnfusedError(reason)
        n, k, m = self.n, self.k, self.m
        R_J, R_T = self.R_J, self.R_T
        R_J[:] = 0.0
        R_T[:] = 0.0
        r = 0
        for o in self.objectives:
            for i, d in enumerate(o.rows.dofs):
                R_J[r, self._row(o.rows.frame, int(d))] = o.weights[i]
                R_T[r, self._target(o.rows, int(d))] = -o.weights[i]
                r += 1
        # the joint box: margins hi - q, q - lo (clamped at 0), capped by the locks' bands
        lo, hi = self._limits = self.robot.limits  # one consistent pair for the layout and the checks
        joint = 6 * len(self.frames)
        floor, cap = self._floor, self._cap
        floor[:] = -INFINITY
        cap[:] = INFINITY
        for j in range(n):
            R_J[k + j, joint + j] = -1.0
            R_J[k + n + j, joint + j] = 1.0
            R_T[k + j, self.one] = INFINITY
            R_T[k + n + j, self.one] = INFINITY
            if self._limited[j]:
                R_T[k + j, self.one] = -lo[j]
                R_T[k + j, self.q_at + j] = 1.0
                R_T[k + n + j, self.one] = hi[j]
                R_T[k + n + j, self.q_at + j] = -1.0
                floor[j] = floor[n + j] = 0.0
                cap[j] = cap[n + j] = UNBOUNDED  # a huge limit acts as one no step reaches
        for box in self.box_terms:
            if isinstance(box, JointLock):
                kk = len(box.index)
                for p, j in enumerate(box.index):
                    cap[n + j] = min(cap[n + j], box.bands[p])
                    cap[j] = min(cap[j], box.bands[kk + p])
        self._hi_q[:] = np.where(self._limited, hi, np.inf)
        self._lo_q[:] = np.where(self._limited, lo, -np.inf)
        # general rows: G = R_G J, h = R_h T
        r = k + 2 * n
        for c in self.row_terms:
            rows = c.rows
            cols = [self._row(rows.frame, int(d)) for d in rows.dofs]
            tcols = [self._target(rows, int(d)) for d in rows.dofs]
            if isinstance(c, IntervalConstraint):
                for sign, fn in ((1.0, c.upper), (-1.0, c.lower)):
                    if fn is None:
                        continue
                    assert isinstance(fn, Bound)
                    for i, (col, tcol) in enumerate(zip(cols, tcols, strict=True)):
                        R_J[r, col] = sign
                        R_T[r, tcol] += sign
                        R_T[r, self.one] += sign * fn.constant[i]
                        R_T[r, self.magnitude[fn.of]] += sign * fn.factor[i]
                        r += 1
            elif isinstance(c, PolygonConstraint):
                fn = c.bound
                assert isinstance(fn, Bound)
                for s in range(c.m):
                    for j, (col, tcol) in enumerate(zip(cols, tcols, strict=True)):
                        R_J[r, col] += c.C[s, j]
                        R_T[r, tcol] += c.C[s, j]
                    R_T[r, self.one] += c.factor * fn.constant[0]
                    R_T[r, self.magnitude[fn.of]] += c.factor * fn.factor[0]
                    r += 1
            else:
                assert isinstance(c, LinearConstraint)
                for s in range(c.m):
                    for j, (col, tcol) in enumerate(zip(cols, tcols, strict=True)):
                        R_J[r, col] -= c.H[s, j]
                        R_T[r, tcol] -= c.H[s, j]
                    R_T[r, self.one] -= c.h[s]
                    r += 1
        # cones: J rows, targets, then the bounds
        eps_at = r + sum(len(c.rows.dofs) for c in self.cone_terms)
        for i, cone in enumerate(self.cone_terms):
            fn = cone.bound
            assert isinstance(fn, Bound)
            for d in cone.rows.dofs:
                R_J[r, self._row(cone.rows.frame, int(d))] = 1.0
                R_T[r, self._target(cone.rows, int(d))] = 1.0
                r += 1
            R_T[eps_at + i, self.one] = fn.constant[0]
            R_T[eps_at + i, self.magnitude[fn.of]] = fn.factor[0]
        # nonlinear check: the general rows of Cartesian constraints on the frames' displacements
        F6 = 6 * len(self.frames)
        cart = np.array([c.frame != "joints" for c in self.row_terms for _ in range(c.m)], dtype=bool)
        self._nl_map[:] = R_J[k + 2 * n : k + 2 * n + m, :F6] * cart[:, None]
        self._nl_mask[:] = np.where(cart, 0.0, -np.inf)
        self._revision = revision

    # -- per step --------------------------------------------------------------------------
    def load(self, q: Array, command: Array) -> bool:
        """This step's data at joint vector ``q`` and command ``dx_d`` (both checked).

        False if the kinematics are not finite (then nothing else is set), True otherwise.
        """
        if self._revisions() != self._revision:
            self._relayout()
        if self.compiled_loops:
            # owned contiguous copies: another array layout would make numba compile anew
            q_in, cmd_in = self._q_in, self._cmd_in
            q_in[:] = q
            cmd_in[:] = command
            finite, self.outside = kernels.load(q_in, cmd_in, self._F64, self._I64)
            if finite:
                for cone in self.cones:
                    if not cone.eps >= 0.0:
                        raise ValueError(f"norm constraint '{cone.term.name}': bound must be >= 0, got {cone.eps}")
            self._q = q
            return bool(finite)
        self.stack.update(q)
        if self._kin_moving.dot(self._kin_zero) != 0.0:  # NaN or inf anywhere makes it NaN
            return False
        T = self.T
        T[:6] = command
        if len(self._carry_map):
            np.dot(self._carry_map, command, out=self._carry_out)
        if self._moving:
            pose_c = self.poses[self._frame_index[self.compiled.command_frame]]
            for fr in self._moving:
                at = self._carried_at[fr]
                T[at : at + 6] = frame_map(inverse(pose_c) @ self.poses[self._frame_index[fr]]) @ command
        x, y, z, a, b, c = command.tolist()
        mt, mr = math.sqrt(x * x + y * y + z * z), math.sqrt(a * a + b * b + c * c)
        self._magnitudes[:] = (mt, mr, math.sqrt(mt * mt + mr * mr))
        self._q_slot[:] = q
        np.dot(self.R_J, self.J, out=self.B)
        np.dot(self.R_T, T, out=self.V)
        box = self._box
        self.outside = bool(box.min() < 0.0)
        np.maximum(box, self._floor, out=box)
        np.minimum(box, self._cap, out=box)
        np.negative(self._margin_lo, out=self.lower)
        M = self.M
        np.dot(M.T, M, out=self.H)
        np.dot(self.r, M, out=self.f)
        for cone in self.cones:
            if not cone.eps >= 0.0:
                raise ValueError(f"norm constraint '{cone.term.name}': bound must be >= 0, got {cone.eps}")
        self._q = q
        return True

    @property
    def limits(self) -> tuple[Array, Array]:
        """The robot's (lower, upper) joint limits this layout was made from."""
        return self._limits

    def data_finite(self) -> bool:
        """True when every number of the loaded step's problem (B, V, H, f) is finite."""
        return bool(self._data.dot(self._data_zero) == 0.0)  # NaN or inf anywhere makes it NaN

    def daqp_data(self) -> tuple[Array, Array, Array, Array, Array]:
        """(H, f, A, b_upper, b_lower) for DAQP: simple bounds on dq first, then the rows."""
        return self.H, self.f, self.G, self._b_upper, self._b_lower

    @property
    def bounded_upper(self) -> NDArray[np.bool_]:
        """Joints with an upper bound on dq (a limit or a lock), fixed at compile time."""
        return self._limited | (self._cap[self.n :] < INFINITY * 0.5)

    @property
    def bounded_lower(self) -> NDArray[np.bool_]:
        """Joints with a lower bound on dq (a limit or a lock), fixed at compile time."""
        return self._limited | (self._cap[: self.n] < INFINITY * 0.5)

    # -- after the solve -------------------------------------------------------------------
    def after(self, dq: Array, tol: float, nonlinear: bool, singular_tol: float | None = None) -> Checked | None:
        """Every check of a solver's dq: the clipped dq, its slack, whether a general row or
        a cone misses by more than ``tol``, the residuals, ``J_c dq`` and (``nonlinear``)
        the FK check. With compiled loops and ``singular_tol``, also the singular-value test
        of the frames of row terms whose bounds the actual motion breaks (``singular``).
        None when dq is not finite. ``slack`` may be a buffer that the next call overwrites."""
        if self.compiled_loops:
            d = np.empty(self.n)
            achieved = np.empty(6)
            stol = 0.0 if singular_tol is None or self.cones else singular_tol
            dq_in = self._dq_in
            dq_in[:] = dq  # an owned contiguous copy (see load)
            finite, gmin, count, frame = kernels.post(
                dq_in, self._q_in, self._F64, self._I64, d, achieved, tol, nonlinear, stol
            )
            return self._checked(d, achieved, tol, nonlinear, gmin, count, frame) if finite else None
        if not np.isfinite(dq).all():
            return None
        d = self.clip(dq)
        s = self.slack(d)
        gmax = max([float(np.abs(self.G).max()) if self.m else 0.0, *(float(np.abs(c.J).max()) for c in self.cones)])
        if kernels.unverifiable(gmax, float(np.abs(d).sum()), self.n, tol):
            return Checked(d, s, True, {}, {}, np.zeros(6), None, None, True)
        found = self.nonlinear(self._q, d) if nonlinear else {}
        achieved = self.J[self.command_rows].dot(d)
        return Checked(d, s, self.violated(s, d, tol), self.residuals(d), found, achieved, None, None)

    def _checked(
        self, d: Array, achieved: Array, tol: float, nonlinear: bool, gmin: float, count: int, frame: int
    ) -> Checked:
        """:class:`Checked` from what :func:`ccmc.kernels.post` left in the buffers."""
        if count < 0:  # the rows cannot be checked to tol in floating point at this dq
            return Checked(d, self._slack, True, {}, {}, achieved, None, None, True)
        bad = gmin < -tol
        if self.cones and not bad:
            bad = any(_norm(cone.J.dot(d) - cone.t) - cone.eps > tol for cone in self.cones)
        residuals = dict(zip(self._objective_names, self._res.tolist()))  # noqa: B905 (same lengths)
        out: dict[str, float] = {}
        if nonlinear:
            out = self._nonlinear_zero.copy()
            for name, w in zip(self._row_term_names, self._worst.tolist()):  # noqa: B905
                if w > 0.0:
                    out[name] = w
            for cone in self.cones:
                i = self._frame_index[cone.term.frame]
                disp = self._D[6 * i : 6 * i + 6][cone.term.rows.dofs]
                out[cone.term.name] = max(0.0, _norm(disp - cone.t) - cone.eps)
        singular = self.frames[frame] if frame >= 0 else None
        active = self._active[:count].tolist()
        return Checked(d, self._slack, bad, residuals, out, achieved, active, singular)

    def clip(self, dq: Array) -> Array:
        """dq clipped into the joint box, exactly: q + dq stays within the limits in floating point."""
        d = np.minimum(np.maximum(dq, self.lower), self.upper)
        q = self._q
        hi = np.maximum(self._hi_q, q)  # a start outside its limits may stay where it is
        lo = np.minimum(self._lo_q, q)
        for _ in range(4):
            qd = q + d
            if min((qd - lo).min(), (hi - qd).min()) >= 0.0:
                break
            d = np.where(qd > hi, np.nextafter(d, -np.inf), d)
            d = np.where(qd < lo, np.nextafter(d, np.inf), d)
        return d

    def slack(self, dq: Array) -> Array:
        """``h - A dq`` of every row: the joint box (lower, upper), then the general rows."""
        return self.h_all - self.A_all.dot(dq)

    def violated(self, s: Array, dq: Array, tol: float) -> bool:
        """True if a general row or a cone misses its bound by more than ``tol``
        (the box rows hold by construction after :meth:`clip`)."""
        if self.m and s[2 * self.n :].min() < -tol:
            return True
        return any(_norm(cone.J.dot(dq) - cone.t) - cone.eps > tol for cone in self.cones) if self.cones else False

    def active(self, s: Array, dq: Array, tol: float, rows: list[int] | None = None) -> tuple[str, ...]:
        """Names of the hard-constraint rows within ``tol`` of their bound, in constraint order
        (``rows``: those rows' indices when already known)."""
        idx = np.flatnonzero(np.abs(s) <= tol).tolist() if rows is None else rows
        if self._simple_box and not self.cones:  # the hot path: no merged box rows, no cones
            names = self.all_names
            if len(idx) > 1:
                idx.sort(key=self._rank.__getitem__)
            return tuple([names[i] for i in idx])
        if not self._simple_box:
            idx = [i for i in idx if i >= 2 * self.n or len(self._box_rows[i]) == 1] + self._merged_active(idx, dq, tol)
        found = [(self._rank[i], self.all_names[i]) if isinstance(i, int) else i for i in idx]
        if self.cones:
            found += [(c.rank, c.term.name) for c in self.cones if abs(_norm(c.J.dot(dq) - c.t) - c.eps) <= tol]
        if len(found) > 1:
            found.sort()
        return tuple(name for _, name in found)

    def _merged_active(self, idx: list[int], dq: Array, tol: float) -> list[Any]:
        """Active original rows of joints whose box side several terms bound (a limit and a lock)."""
        n = self.n
        out: list[Any] = []
        q = self._q
        for i in idx:
            if i >= 2 * n or len(self._box_rows[i]) <= 1:
                continue
            j, upper = (i - n, True) if i >= n else (i, False)
            motion = float(dq[j]) if upper else -float(dq[j])
            for rank, name, term, p in self._box_rows[i]:
                if isinstance(term, JointLock):
                    h = float(term.bands[p])
                elif upper:
                    h = max(float(self._limits[1][j] - q[j]), 0.0)
                else:
                    h = max(float(q[j] - self._limits[0][j]), 0.0)
                if abs(h - motion) <= tol:
                    out.append((rank, name))
        return out

    def residuals(self, dq: Array) -> dict[str, float]:
        """Per objective, the weighted residual norm ``||W (J dq - target)||``."""
        e = self.M.dot(dq)
        e += self.r
        if len(self.objectives) == 1:
            return {self.objectives[0].name: _norm(e)}
        e *= e
        sums = np.add.reduceat(e, self._obj_starts).tolist()
        return {o.name: math.sqrt(s) for o, s in zip(self.objectives, sums, strict=True)}

    def nonlinear(self, q: Array, dq: Array) -> dict[str, float]:
        """Per hard constraint, how far FK at q + dq violates it (0 where it holds)."""
        self.chain.update(q + dq)
        self.stack.place_poses(self._moved)
        D = _displacements(self.poses, self._moved)
        out = dict.fromkeys((c.name for c in self.compiled.constraints), 0.0)
        if self.m:
            over = self._nl_map.dot(D)
            over -= self.h
            over += self._nl_mask
            worst = np.maximum.reduceat(over, self._row_starts).tolist()
            for c, w in zip(self.row_terms, worst, strict=True):
                if w > 0.0:
                    out[c.name] = w
        for cone in self.cones:
            i = self._frame_index[cone.term.frame]
            disp = D[6 * i : 6 * i + 6][cone.term.rows.dofs]
            out[cone.term.name] = max(0.0, _norm(disp - cone.t) - cone.eps)
        return out


def _arena(
    slots: tuple[str, ...], sizes: dict[str, int], dtype: Any, header: bool = False
) -> tuple[NDArray[Any], dict[str, NDArray[Any]]]:
    """One zeroed buffer with a named view per slot, in ``slots`` order.

    With ``header``, the buffer starts with the offset and size of every slot of the float
    arena and then of this one (see :data:`ccmc.kernels.HEADER`), so compiled code finds its views.
    """
    start = kernels.HEADER if header else 0
    total = start + sum(sizes[s] for s in slots)
    buf = np.zeros(total, dtype=dtype)
    views: dict[str, NDArray[Any]] = {}
    at = start
    for s in slots:
        views[s] = buf[at : at + sizes[s]]
        at += sizes[s]
    return buf, views


def _offsets(buf: NDArray[Any], views: dict[str, NDArray[Any]], slots: tuple[str, ...]) -> list[int]:
    """Offset (in items) of each slot's view in ``buf``."""
    base = buf.__array_interface__["data"][0]
    return [(views[s].__array_interface__["data"][0] - base) // buf.itemsize for s in slots]


def _norm(v: Array) -> float:
    return math.sqrt(float(v.dot(v)))


def _displacements(before: Array, after: Array) -> Array:
    """Stacked 6-vectors [p; rotation vector] of each frame's motion, in its coordinates at q."""
    F = len(before)
    R0T = before[:, :3, :3].transpose(0, 2, 1)
    rel = np.matmul(R0T, after[:, :3, :]).tolist()  # [R0'R1 | R0'p1]
    shift = np.matmul(R0T, before[:, :3, 3:]).tolist()  # R0'p0
    out = np.empty(6 * F)
    for i in range(F):
        r, s = rel[i], shift[i]
        out[6 * i : 6 * i + 6] = (r[0][3] - s[0][0], r[1][3] - s[1][0], r[2][3] - s[2][0], *_rotation_vector(r))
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
