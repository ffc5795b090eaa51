"""Where each term's rows live in the stacked arrays, and their constant coefficients.

Every step's problem is two matrix products over stacked vectors:

* ``J``: the body Jacobians of every task frame (6 rows each), the identity (joint space),
  then the rows that step sources write (:class:`~ccmc.terms.rows.StepRows`);
* ``T``: the command, the command carried into other frames (eq. 14-15), constant targets,
  a 0, a 1, the magnitudes |dx_d[x, y, z]|, |dx_d[rx, ry, rz]|, |dx_d|, q, then the step
  sources' targets.

``B = R_J J`` and ``V = R_T T`` stack, in this order,

=====================  ======================  ===========================================
rows of B              rows of V               from
=====================  ======================  ===========================================
``M`` (k)              ``r`` (k)               objectives: ``||M dq + r||^2``
``-I`` (n)             lower margins (n)       the joint box, merged over the box rows
``I`` (n)              upper margins (n)
``G`` (mg)             ``h`` (mg)              general rows ``G dq <= h``
box rows (mb)          their bounds (mb)       joint limits and locks, row by row
cone ``J`` (kc)        cone ``t`` (kc)         cones ``||J dq - t|| <= eps``
                       eps (nc)
=====================  ======================  ===========================================

:class:`Layout` reads only the terms' blocks: a block of a :class:`~ccmc.terms.rows.FrameRows`
source becomes constant coefficients in ``R_J`` and ``R_T``; one of a step source, coefficients
on the source's own rows of ``J`` and ``T``. The layout is filled again when a term's weights
or bounds or the robot's limits change (their revisions); its shape never changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccmc.errors import CompileError
from ccmc.kinematics.chain import Chain
from ccmc.kinematics.transforms import Array, frame_map, inverse
from ccmc.terms.base import Term
from ccmc.terms.rows import FrameRows, StepRows

INFINITY = 1e30
"""An absent bound (DAQP's infinity)."""


@dataclass(frozen=True)
class Rows:
    """Where one term's rows are: ``B[b]`` and ``V[v]`` (a cone also ``V[eps]``)."""

    term: Term
    index: int
    """The term's place in the layout's term list (and its block's in :attr:`Layout.blocks`)."""
    stack: str
    b: slice
    v: slice
    eps: int = -1


class Layout:
    """The stacked layout of a compiled task's terms (see the module doc); built once."""

    def __init__(
        self,
        terms: list[Term],
        chain: Chain,
        frames: tuple[str, ...],
        command_frame: str,
        n: int,
        limits: tuple[Array, Array],
    ) -> None:
        self.terms = terms
        self.n = n
        self.frames = frames
        self.command_frame = command_frame
        self._frame_index = {f: i for i, f in enumerate(frames)}
        blocks = [t.block(limits) for t in terms]
        self.blocks = blocks
        F = len(frames)
        # -- rows ------------------------------------------------------------------------
        objective = [i for i, b in enumerate(blocks) if b.stack == "objective"]
        general = [i for i, b in enumerate(blocks) if b.stack == "inequality" and not b.box]
        box = [i for i, b in enumerate(blocks) if b.stack == "inequality" and b.box]
        cones = [i for i, b in enumerate(blocks) if b.stack == "cone"]
        self.k = sum(blocks[i].count for i in objective)
        self.mg = sum(blocks[i].count for i in general)
        self.mb = sum(blocks[i].count for i in box)
        self.kc = sum(blocks[i].count for i in cones)
        self.nc = len(cones)
        k, mg, mb = self.k, self.mg, self.mb
        self.nB = k + 2 * n + mg + mb + self.kc
        self.nV = self.nB + self.nc
        self.rows: list[Rows] = [None] * len(blocks)  # type: ignore[list-item]
        at = 0
        for i in objective:
            c = blocks[i].count
            self.rows[i] = Rows(terms[i], i, "objective", slice(at, at + c), slice(at, at + c))
            at += c
        at = k + 2 * n
        for i in (*general, *box):
            c = blocks[i].count
            self.rows[i] = Rows(terms[i], i, "inequality", slice(at, at + c), slice(at, at + c))
            at += c
        eps_at = self.nB
        for j, i in enumerate(cones):
            c = blocks[i].count
            self.rows[i] = Rows(terms[i], i, "cone", slice(at, at + c), slice(at, at + c), eps_at + j)
            at += c
        self.objective = [self.rows[i] for i in objective]
        self.general = [self.rows[i] for i in general]
        self.box = [self.rows[i] for i in box]
        self.cones = [self.rows[i] for i in cones]
        # -- step sources: their own rows of J and entries of T --------------------------
        self.step_sources: list[tuple[StepRows, int]] = []
        seen: dict[int, int] = {}
        at = 0
        for b in blocks:
            src = b.source
            if isinstance(src, StepRows) and id(src) not in seen:
                seen[id(src)] = at
                self.step_sources.append((src, at))
                at += src.size
        self.S = at
        self._step_at = seen
        self.nJ = 6 * F + n + self.S
        # -- targets: T = [command | carried | constants | 0 | 1 | |v| |w| |dx| | q | step targets]
        mounts = chain.mounts
        cmd = command_frame
        frame_sources = [b.source for b in blocks if isinstance(b.source, FrameRows)]
        carried = sorted({s.frame for s in frame_sources if s.target_kind == "carried" and s.frame != cmd})
        fixed = [f for f in carried if mounts[f].segment == mounts[cmd].segment]
        self.moving = [f for f in carried if f not in fixed]
        """Carried frames on another link than the command frame's: their map changes each step."""
        self.carried_at = {f: 6 + 6 * i for i, f in enumerate(fixed + self.moving)}
        self.carry_rows = np.zeros((6 * len(fixed), 6))
        """Stacked constant twist maps of the fixed carried frames (eq. 14-15)."""
        for i, f in enumerate(fixed):
            self.carry_rows[6 * i : 6 * i + 6] = frame_map(inverse(mounts[cmd].offset) @ mounts[f].offset)
        size = 6 + 6 * len(carried)
        self.constants: list[tuple[int, Array]] = []
        self._constant_at: dict[int, int] = {}
        for s in frame_sources:
            if s.target_kind == "constant" and id(s) not in self._constant_at:
                assert s.constant is not None
                self._constant_at[id(s)] = size
                self.constants.append((size, np.asarray(s.constant, dtype=float)))
                size += len(s.constant)
        self.zero, self.one = size, size + 1
        self.magnitude = {"translation": size + 2, "rotation": size + 3, "all": size + 4}
        self.q_at = size + 5
        self.step_target_at = size + 5 + n
        self.nT = self.step_target_at + self.S
        self.n_fixed = len(fixed)
        # -- names, in constraint order, of the rows the checker reads ---------------------
        order = {id(t): r for r, t in enumerate(t for t in terms if t.constraint)}
        big = 1 + max([*(b.count for b in blocks), 1])
        self.row_names: list[str] = []
        """Names of the general then box rows (``slack[2n:]`` of the checker)."""
        self.row_rank: list[int] = []
        for rows in (*self.general, *self.box):
            blk = blocks[rows.index]
            self.row_names += list(blk.names)
            self.row_rank += [order[id(rows.term)] * big + i for i in range(blk.count)]
        self.cone_rank = [order[id(r.term)] * big for r in self.cones]
        for i, b in enumerate(blocks):
            if b.box and not (
                isinstance(b.source, FrameRows)
                and b.source.frame == "joints"
                and all(np.count_nonzero(row) == 1 and abs(row).max() == 1.0 for row in b.C)
            ):
                raise CompileError(f"term '{terms[i].name}': box rows are +-1 on one joint each")
            if b.dynamic is not None and (b.box or b.floor is not None or b.cap is not None):
                raise CompileError(f"term '{terms[i].name}': a bound function cannot clamp or bound joints directly")

    # -- columns ---------------------------------------------------------------------------
    def jacobian_row(self, source: FrameRows | StepRows, d: int) -> int:
        """The row of J that holds row ``d`` of ``source``."""
        if isinstance(source, StepRows):
            return 6 * len(self.frames) + self.n + self._step_at[id(source)] + d
        dof = int(source.dofs[d])
        if source.frame == "joints":
            return 6 * len(self.frames) + dof
        return 6 * self._frame_index[source.frame] + dof

    def target_column(self, source: FrameRows | StepRows, d: int) -> int:
        """The entry of T that holds row ``d`` of ``source``'s target."""
        if isinstance(source, StepRows):
            return self.step_target_at + self._step_at[id(source)] + d
        dof = int(source.dofs[d])
        kind = source.target_kind
        if kind == "zero":
            return self.zero
        if kind == "command" or (kind == "carried" and source.frame == self.command_frame):
            return dof
        if kind == "carried":
            return self.carried_at[source.frame] + dof
        return self._constant_at[id(source)] + dof

    def frame_rows(self, frame: str) -> slice:
        """Rows of ``frame``'s body Jacobian in J."""
        at = 6 * self._frame_index[frame]
        return slice(at, at + 6)

    # -- coefficients (filled again after a change) ------------------------------------------
    def fill(self, limits: tuple[Array, Array], R_J: Array, R_T: Array, floor: Array, cap: Array) -> None:
        """``R_J``, ``R_T`` and the clamps of the general and box rows from the terms' blocks now."""
        blocks = [t.block(limits) for t in self.terms]
        for old, new, term in zip(self.blocks, blocks, self.terms, strict=True):
            if new.count != old.count or new.source is not old.source or new.stack != old.stack:
                raise CompileError(f"term '{term.name}' changed its rows' structure; compile the task anew")
        self.blocks = blocks
        R_J[:] = 0.0
        R_T[:] = 0.0
        n, k = self.n, self.k
        joints = 6 * len(self.frames)
        for j in range(n):  # the merged box rows: -dq <= lower margin, dq <= upper margin
            R_J[k + j, joints + j] = -1.0
            R_J[k + n + j, joints + j] = 1.0
        floor[:] = -np.inf
        cap[:] = np.inf
        clamp_at = k + 2 * n
        for rows, blk in zip(self.rows, blocks, strict=True):
            src = blk.source
            cols = [self.jacobian_row(src, d) for d in range(src.size)]  # type: ignore[arg-type]
            tcols = [self.target_column(src, d) for d in range(src.size)]  # type: ignore[arg-type]
            r0 = rows.b.start
            sign = -1.0 if blk.stack == "objective" else 1.0  # r = -C t; h = C t + beta; cone t = C t
            for r in range(blk.count):
                for d in range(src.size):
                    coefficient = float(blk.C[r, d])
                    if coefficient != 0.0:
                        R_J[r0 + r, cols[d]] += coefficient
                        R_T[r0 + r, tcols[d]] += sign * coefficient
            if blk.stack == "objective":
                continue
            beta = [rows.eps] if blk.stack == "cone" else list(range(r0, r0 + blk.count))
            for r, row in enumerate(beta):
                R_T[row, self.one] += float(blk.a[r])
                if blk.b is not None and blk.b[r] != 0.0:
                    assert blk.of is not None
                    R_T[row, self.magnitude[blk.of[r]]] += float(blk.b[r])
            if blk.Q is not None:
                assert isinstance(src, FrameRows) and src.frame == "joints", "Q applies to joint-space rows"
                for r in range(blk.count):
                    for d in range(src.size):
                        if blk.Q[r, d] != 0.0:
                            R_T[r0 + r, self.q_at + int(src.dofs[d])] += float(blk.Q[r, d])
            if blk.stack == "inequality":
                at = slice(r0 - clamp_at, r0 - clamp_at + blk.count)
                if blk.floor is not None:
                    floor[at] = blk.floor
                if blk.cap is not None:
                    cap[at] = blk.cap

    def box_tables(self) -> tuple[Array, Array, Array, Array, Array]:
        """Per joint and side, the box rows that bound it, as (n, width) indices into the box
        rows (-1 pads); and the exact limits: per joint whether a limit bounds it, its upper
        and lower limit (the tightest over the terms)."""
        n = self.n
        up: list[list[int]] = [[] for _ in range(n)]
        lo: list[list[int]] = [[] for _ in range(n)]
        limited = np.zeros(n, dtype=bool)
        hi_q, lo_q = np.full(n, np.inf), np.full(n, -np.inf)
        at = 0
        for rows in self.box:
            blk = self.blocks[rows.index]
            src = blk.source
            assert isinstance(src, FrameRows) and src.frame == "joints"
            for r in range(blk.count):
                d = int(np.flatnonzero(blk.C[r])[0])
                j = int(src.dofs[d])
                positive = blk.C[r, d] > 0
                (up if positive else lo)[j].append(at + r)
                if blk.Q is not None:
                    limited[j] = True
                    if positive:
                        hi_q[j] = min(hi_q[j], float(blk.a[r]))
                    else:
                        lo_q[j] = max(lo_q[j], -float(blk.a[r]))
            at += blk.count
        width = max([1, *(len(x) for x in up + lo)])

        def table(lists: list[list[int]]) -> Array:
            return np.array([x + [-1] * (width - len(x)) for x in lists], dtype=np.int64)

        return table(up), table(lo), limited, hi_q, lo_q
