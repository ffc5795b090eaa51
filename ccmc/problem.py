"""One step's problem, stacked: built once for a compiled task, loaded every step.

:class:`StepProblem` holds every per-step array of a task in one float and one index buffer
(the compiled loops of :mod:`ccmc.kernels` take those two), as named views, laid out by
:class:`~ccmc.layout.Layout`. A :meth:`StepProblem.load` at joint vector q and command dx_d
runs the kinematics of every task frame at once, lets the step sources write their rows
(:class:`StepView`), and forms ``B = R_J J``, ``V = R_T T``, the merged joint box, ``H = M'M``
and ``f = M'r``. After it, the problem a backend solves is

    min 1/2 dq' H dq + f' dq   s.t.   G dq <= h,   lower <= dq <= upper,
                                      ||J_c dq - t_c|| <= eps_c  (each cone c)

(``lower``/``upper`` are ``+-INFINITY`` where nothing bounds a joint). All are views into the
buffers, overwritten by the next load: the object a backend receives, like qpsolvers' Problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ccmc import kernels
from ccmc.kinematics.chain import Chain
from ccmc.kinematics.stack import FrameStack
from ccmc.kinematics.transforms import Array, frame_map, inverse
from ccmc.layout import INFINITY, Layout
from ccmc.terms.base import Term
from ccmc.terms.rows import FrameRows, StepRows


@dataclass(frozen=True)
class Cone:
    """A cone's data after a load: ``||J dq - t|| <= eps`` (views; ``eps`` is one entry)."""

    name: str
    J: Array
    t: Array
    eps_view: Array
    rank: int
    """Its place in constraint order (for sorting active names)."""

    @property
    def eps(self) -> float:
        return float(self.eps_view[0])


class StepView:
    """What a step's own functions read (step sources, bound functions): q, the command, and
    every task frame's pose (4x4, base) and body Jacobian (6, n) at q.

    The problem's own view reads its buffers (always the loaded step); :meth:`at` makes one
    from a robot at some q, e.g. to check a step source's rows against finite differences.
    """

    def __init__(self, poses: dict[str, Array], jacobians: dict[str, Array], command_frame: str, n: int) -> None:
        self._poses = poses
        self._jacobians = jacobians
        self.command_frame = command_frame
        self.q: Array = np.zeros(n)
        self.command: Array = np.zeros(6)

    @classmethod
    def at(cls, robot: Any, q: Array, command: Array, command_frame: str) -> StepView:
        """A view of ``robot`` at ``q`` with ``command`` in ``command_frame`` (every robot frame)."""
        kin = robot.kinematics(q)
        view = cls({f: k.pose for f, k in kin.items()}, {f: k.jacobian for f, k in kin.items()}, command_frame, robot.n)
        view.q, view.command = np.asarray(q, dtype=float), np.asarray(command, dtype=float)
        return view

    def pose(self, frame: str) -> Array:
        return self._poses[frame]

    def jacobian(self, frame: str) -> Array:
        return self._jacobians[frame]

    def carried(self, frame: str) -> Array:
        """The command carried into ``frame`` (eq. 14-15): the twist of ``frame`` moving rigidly
        with the command frame by dx_d."""
        c = self.command_frame
        if frame == c:
            return self.command
        return frame_map(inverse(self.pose(c)) @ self.pose(frame)) @ self.command

    @property
    def command_translation(self) -> float:
        v = self.command[:3]
        return math.sqrt(float(v.dot(v)))

    @property
    def command_rotation(self) -> float:
        v = self.command[3:]
        return math.sqrt(float(v.dot(v)))


class StepProblem:
    """The stacked problem of a compiled task (see the module doc): build once, load per step."""

    def __init__(
        self,
        terms: list[Term],
        chain: Chain,
        frames: tuple[str, ...],
        command_frame: str,
        limits: tuple[Array, Array],
        locked: NDArray[np.bool_],
        compiled_loops: bool = True,
    ) -> None:
        n = self.n = chain.n
        self.chain = chain
        self.frames = frames
        lay = self.layout = Layout(terms, chain, frames, command_frame, n, limits)
        self._limits = limits
        F = len(frames)
        k, mg, mb = lay.k, lay.mg, lay.mb
        nB, nV, nJ, nT = lay.nB, lay.nV, lay.nJ, lay.nT
        self.k, self.m, self.mb = k, mg, mb
        g = chain.n_groups
        nt, no = len(lay.general), len(lay.objective)
        self._free = np.flatnonzero(~locked)
        rank_dofs = self._rank_dofs()
        self._rank_index = {f: (d[:, None] * n + self._free[None, :]) for f, d in rank_dofs.items()}
        """Per constrained frame, the flat indices of its constrained rows x free columns in its J."""
        rank_total = sum(len(d) * len(self._free) for d in rank_dofs.values())
        width = lay.box_tables()[0].shape[1]
        sizes = {
            "kin": 16 * F + nJ * n, "moved": 16 * F, "T": nT, "R_J": nB * nJ, "R_T": nV * nT, "B": nB * n,
            "V": nV, "H": n * n, "f": n, "b_lower": n + mg, "floor": mg + mb, "cap": mg + mb, "hi_q": n, "lo_q": n,
            "nl_map": mg * 6 * F, "nl_mask": mg, "carry": len(lay.carry_rows) * 6, "slack": 2 * n + mg + mb, "e": k,
            "qd": n, "D": 6 * F, "worst": nt, "cvec": 1 + 3 * n, "flat": 32 * g, "Bc": len(chain.group_values),
            "offsets": 16 * F, "base": 16 * F, "res": no, "sv": 2,
        }  # fmt: skip
        isizes = {
            "dims": len(kernels.DIMS), "src": 16 * F, "fgroup": F, "axis": 3 * n, "origin": 3 * n, "rev": n,
            "jgroup": n, "row_starts": nt, "obj_starts": no, "active": 2 * n + mg + mb, "term_frame": nt,
            "rank_off": F + 1, "rank_rows": F, "rank_idx": rank_total, "Bc_ptr": 16 * g + 1,
            "Bc_col": len(chain.group_values), "box_up": n * width, "box_lo": n * width,
        }  # fmt: skip
        self._F64, fv = _arena(kernels.FLOAT_SLOTS, sizes, float)
        self._I64, iv = _arena(kernels.INDEX_SLOTS, isizes, np.int64, header=True)
        self._fv, self._iv = fv, iv
        at_B = _offsets(self._F64, fv, ("B",))[0]  # B, V, H, f: adjacent, one finiteness check
        self._data = self._F64[at_B : at_B + sizes["B"] + sizes["V"] + sizes["H"] + sizes["f"]]
        self._data_zero = np.zeros(len(self._data))
        # poses and frame Jacobians in one buffer (one finiteness check), then joint space, step rows
        self._kin = fv["kin"]
        self.poses = self._kin[: 16 * F].reshape(F, 4, 4)
        self.J = self._kin[16 * F :].reshape(nJ, n)
        self.J[6 * F : 6 * F + n] = np.eye(n)
        self._kin_frames = self._kin[: 16 * F + 6 * F * n]
        self._kin_zero = np.zeros_like(self._kin_frames)
        self.stack = FrameStack(chain, frames, self.poses, self.J[: 6 * F].reshape(F, 6, n))
        self._moved = fv["moved"].reshape(F, 4, 4)
        self.T = fv["T"]
        self.T[lay.one] = 1.0
        for at, x in lay.constants:
            self.T[at : at + len(x)] = x
        self._carry_out = self.T[6 : 6 + 6 * lay.n_fixed]
        self._magnitudes = self.T[lay.magnitude["translation"] : lay.magnitude["translation"] + 3]
        self._q_slot = self.T[lay.q_at : lay.q_at + n]
        self._J_step = self.J[6 * F + n :]
        self._T_step = self.T[lay.step_target_at :]
        self.R_J = fv["R_J"].reshape(nB, nJ)
        self.R_T = fv["R_T"].reshape(nV, nT)
        self.B = fv["B"].reshape(nB, n)
        self.V = fv["V"]
        self.M = self.B[:k]
        self.r = self.V[:k]
        """``-W target``: the objective is ``||M dq + r||^2``."""
        self.A_all = self.B[k : k + 2 * n + mg + mb]
        """The merged box rows, the general rows and the box rows one by one."""
        self.h_all = self.V[k : k + 2 * n + mg + mb]
        self._margin_lo = self.V[k : k + n]
        self.upper = self.V[k + n : k + 2 * n]
        self.G = self.B[k + 2 * n : k + 2 * n + mg]
        self.h = self.V[k + 2 * n : k + 2 * n + mg]
        self._clamped = self.V[k + 2 * n : k + 2 * n + mg + mb]
        self._box_values = self.V[k + 2 * n + mg : k + 2 * n + mg + mb]
        self._b_upper = self.V[k + n : k + 2 * n + mg]  # DAQP's [simple bounds; rows]
        self._b_lower = fv["b_lower"]
        self._b_lower[:] = -INFINITY
        self.lower = self._b_lower[:n]
        self.H = fv["H"].reshape(n, n)
        self.f = fv["f"]
        self._floor, self._cap = fv["floor"], fv["cap"]
        self._hi_q, self._lo_q = fv["hi_q"], fv["lo_q"]
        self._nl_map = fv["nl_map"].reshape(mg, 6 * F)
        self._nl_mask = fv["nl_mask"]
        self._carry_map = fv["carry"].reshape(-1, 6)
        self._carry_map[:] = lay.carry_rows
        self._box_up = iv["box_up"].reshape(n, width)
        self._box_lo = iv["box_lo"].reshape(n, width)
        self._box_ext = np.full(mb + 1, INFINITY)  # the box rows' values, then the "no row" entry (-1)
        self._box_scratch = np.zeros((n, width))
        self.cones = [
            Cone(rows.term.name, self.B[rows.b], self.V[rows.v], self.V[rows.eps : rows.eps + 1], rank)
            for rows, rank in zip(lay.cones, lay.cone_rank, strict=True)
        ]
        self.view = StepView(
            {f: self.poses[i] for i, f in enumerate(frames)},
            {f: self.J[lay.frame_rows(f)] for f in frames},
            command_frame,
            n,
        )
        self._per_step = bool(lay.step_sources or lay.moving)
        """True when Python writes some of a step's data (step sources, moving carried frames)."""
        self.compiled_loops = compiled_loops and kernels.AVAILABLE
        """True when :mod:`ccmc.kernels` (numba) runs the step's data and checks."""
        self._q_in, self._cmd_in, self._dq_in = np.zeros(n), np.zeros(6), np.zeros(n)
        self._slack, self._D, self._worst = fv["slack"], fv["D"], fv["worst"]
        self._res, self._sv, self._active = fv["res"], fv["sv"], iv["active"]
        # what the checker names, fixed with the layout's shape
        self._objective_names = [r.term.name for r in lay.objective]
        self._general_names = [r.term.name for r in lay.general]
        self._nonlinear_zero = {t.name: 0.0 for t in lay.terms if t.constraint}
        self._nonlinear_python = [
            r for r in (*lay.general, *lay.cones)
            if isinstance(lay.blocks[r.index].source, StepRows)
            or (r.stack == "cone" and lay.blocks[r.index].source.frame != "joints")
        ]  # fmt: skip
        """The rows whose FK check is Python's: step sources' rows, and cones on a frame."""
        self.target_columns = [
            np.array([lay.target_column(b.source, d) for d in range(b.source.size)], dtype=np.intp)  # type: ignore[arg-type]
            for b in lay.blocks
        ]
        """Per term (layout order), the entries of T that hold its source's target."""
        self.outside = False
        """After a load: a limited joint started outside its limits."""
        self.exact_names = frozenset(t.name for t in lay.terms if t.exact)
        """Constraints whose actual motion (FK at q + dq) must hold, or the step does not move."""
        own = StepRows.started_outside
        self._outside_sources = [s for s, _ in lay.step_sources if type(s).started_outside is not own]
        self._finite: bool | None = None
        """After a compiled load: whether the problem's data are finite (None: not checked yet)."""
        self._fill_kernel_constants(rank_dofs)
        self.relayout(limits)
        if self.compiled_loops:
            self._warm_up()

    # -- layout (compile time, and after a change) -----------------------------------------
    def relayout(self, limits: tuple[Array, Array]) -> None:
        """Fill the coefficients from the terms' blocks now (weights, bounds) and ``limits``."""
        lay = self.layout
        lay.fill(limits, self.R_J, self.R_T, self._floor, self._cap)
        self._limits = limits
        up, lo, limited, hi_q, lo_q = lay.box_tables()
        self._box_up[:] = up
        self._box_lo[:] = lo
        self._limited: NDArray[np.bool_] = np.asarray(limited, dtype=bool)
        self._hi_q[:] = hi_q
        self._lo_q[:] = lo_q
        self._dynamic = [(lay.rows[i], b.dynamic) for i, b in enumerate(lay.blocks) if b.dynamic is not None]
        # the FK check of general rows: their coefficients on the frames' displacements, and h
        F6 = 6 * len(self.frames)
        k, n, mg = lay.k, self.n, lay.mg
        cart = np.zeros(mg, dtype=bool)
        for rows in lay.general:
            blk = lay.blocks[rows.index]
            src = blk.source
            frame_rows = src.frame != "joints" and isinstance(src, FrameRows)
            cart[rows.b.start - k - 2 * n : rows.b.stop - k - 2 * n] = frame_rows
        self._nl_map[:] = self.R_J[k + 2 * n : k + 2 * n + mg, :F6] * cart[:, None]
        self._nl_mask[:] = np.where(cart, 0.0, -np.inf)

    @property
    def limits(self) -> tuple[Array, Array]:
        """The robot's (lower, upper) joint limits this layout was made from."""
        return self._limits

    @property
    def bounded_upper(self) -> NDArray[np.bool_]:
        """Joints with an upper bound on dq (a limit or a lock), fixed at compile time."""
        return np.asarray((self._box_up >= 0).any(axis=1))

    @property
    def bounded_lower(self) -> NDArray[np.bool_]:
        """Joints with a lower bound on dq (a limit or a lock), fixed at compile time."""
        return np.asarray((self._box_lo >= 0).any(axis=1))

    def _rank_dofs(self) -> dict[str, Array]:
        """Per Cartesian frame of a constraint's frame rows, its constrained DOF (the singular test)."""
        lay = self.layout
        dofs: dict[str, set[int]] = {}
        for rows in (*lay.general, *lay.cones):
            blk = lay.blocks[rows.index]
            src = blk.source
            if src.frame == "joints" or not isinstance(src, FrameRows):
                continue
            used = np.flatnonzero(np.any(blk.C != 0.0, axis=0))
            dofs.setdefault(src.frame, set()).update(int(src.dofs[d]) for d in used)
        return {f: np.array(sorted(d)) for f, d in dofs.items() if 0 < len(d) <= len(self._free)}

    def _fill_kernel_constants(self, rank_dofs: dict[str, Array]) -> None:
        """The chain's constants and the index tables the compiled loops read."""
        chain, stack, lay = self.chain, self.stack, self.layout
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
        k2n = lay.k + 2 * n
        iv["row_starts"][:] = [rows.b.start - k2n for rows in lay.general]
        iv["obj_starts"][:] = [rows.b.start for rows in lay.objective]
        self._obj_starts = iv["obj_starts"]
        self._row_starts = iv["row_starts"]
        at = 0
        for i, f in enumerate(self.frames):
            iv["rank_off"][i] = at
            d = rank_dofs.get(f)
            iv["rank_rows"][i] = 0 if d is None else len(d)
            if d is not None:
                index = (d[:, None] * n + self._free[None, :]).reshape(-1)
                iv["rank_idx"][at : at + len(index)] = index
                at += len(index)
        iv["rank_off"][F] = at
        at_frame = lay._frame_index
        frame_of = [lay.blocks[rows.index].source.frame for rows in lay.general]
        iv["term_frame"][:] = [at_frame[f] if f in rank_dofs else -1 for f in frame_of]
        dims = {
            "n": n, "F": F, "g": chain.n_groups, "k": lay.k, "m": lay.mg, "kc": lay.kc, "nc": lay.nc,
            "nT": lay.nT, "nJ": lay.nJ, "nB": lay.nB, "nV": lay.nV, "K6": 6 * lay.n_fixed,
            "nterms": len(lay.general), "nobj": len(lay.objective), "mag": lay.magnitude["translation"],
            "q_at": lay.q_at, "cmd": at_frame[lay.command_frame], "nfree": len(self._free), "mb": lay.mb,
            "bw": self._box_up.shape[1],
        }  # fmt: skip
        iv["dims"][:] = [dims[name] for name in kernels.DIMS]
        FS, IS = kernels.FLOAT_SLOTS, kernels.INDEX_SLOTS
        header = [
            *_offsets(self._F64, fv, FS), *[len(fv[x]) for x in FS],
            *_offsets(self._I64, iv, IS), *[len(iv[x]) for x in IS],
        ]  # fmt: skip
        self._I64[: len(header)] = header

    def _warm_up(self) -> None:
        """Run the compiled loops once, so that numba's compile (or cache load) happens here,
        when the controller is built, not in its first control step."""
        lo, hi = self._limits
        q = np.clip(np.zeros(self.n), lo, hi)
        if self.load(q, np.zeros(6)):
            kernels.post(np.zeros(self.n), q, self._F64, self._I64, np.empty(self.n), np.empty(6), 1e-6, True, 1e-9)

    # -- per step --------------------------------------------------------------------------
    def load(self, q: Array, command: Array) -> bool:
        """This step's data at joint vector ``q`` and command ``dx_d`` (both checked).

        False if the kinematics are not finite (then nothing else is set), True otherwise.
        """
        view = self.view
        view.q, view.command = q, command
        if self.compiled_loops:
            # owned contiguous copies: another array layout would make numba compile anew
            q_in, cmd_in = self._q_in, self._cmd_in
            q_in[:] = q
            cmd_in[:] = command
            if not self._per_step:
                finite, self.outside, self._finite = kernels.load(q_in, cmd_in, self._F64, self._I64)
            else:
                finite = kernels.kinematics(q_in, self._F64, self._I64)
                if finite:
                    self._write_step_rows(command)
                    self.outside, self._finite = kernels.assemble(q_in, cmd_in, self._F64, self._I64)
            if finite and self._dynamic:
                self._add_dynamic()
                self._finite = None  # the functions' values: checked by data_finite
            return bool(finite)
        self._finite = None
        self.stack.update(q)
        if self._kin_frames.dot(self._kin_zero) != 0.0:  # NaN or inf anywhere makes it NaN
            return False
        if self._per_step:
            self._write_step_rows(command)
        T = self.T
        T[:6] = command
        if len(self._carry_map):
            np.dot(self._carry_map, command, out=self._carry_out)
        x, y, z, a, b, c = command.tolist()
        mt, mr = math.sqrt(x * x + y * y + z * z), math.sqrt(a * a + b * b + c * c)
        self._magnitudes[:] = (mt, mr, math.sqrt(mt * mt + mr * mr))
        self._q_slot[:] = q
        np.dot(self.R_J, self.J, out=self.B)
        np.dot(self.R_T, T, out=self.V)
        clamped = self._clamped
        self.outside = bool(len(clamped) and (clamped < self._floor).any())
        np.maximum(clamped, self._floor, out=clamped)
        np.minimum(clamped, self._cap, out=clamped)
        if self._dynamic:
            self._add_dynamic()
        ext = self._box_ext
        ext[:-1] = self._box_values
        ext.take(self._box_up, out=self._box_scratch).min(axis=1, out=self.upper)
        ext.take(self._box_lo, out=self._box_scratch).min(axis=1, out=self._margin_lo)
        np.negative(self._margin_lo, out=self.lower)
        M = self.M
        np.dot(M.T, M, out=self.H)
        np.dot(self.r, M, out=self.f)
        return True

    def started_outside(self) -> list[str]:
        """After a load: why step sources start where their rows only forbid going deeper."""
        return [text for s in self._outside_sources if (text := s.started_outside())]

    def _write_step_rows(self, command: Array) -> None:
        """Python's part of a load: the step sources' rows and the moving carried targets."""
        lay = self.layout
        view = self.view
        for source, at in lay.step_sources:
            source.write(view, self._J_step[at : at + source.size], self._T_step[at : at + source.size])
        for f in lay.moving:
            at = lay.carried_at[f]
            self.T[at : at + 6] = view.carried(f)

    def _add_dynamic(self) -> None:
        """The bound functions' values, added to their rows' bounds (a cone: its eps)."""
        for rows, fn in self._dynamic:
            assert fn is not None
            value = np.asarray(fn(self.view), dtype=float).reshape(-1)
            if rows.stack == "cone":
                self.V[rows.eps] += value[0]
            else:
                self.V[rows.v] += value

    def data_finite(self) -> bool:
        """True when every number of the loaded step's problem (B, V, H, f) is finite."""
        if self._finite is not None:  # the compiled loops checked them as they wrote them
            return bool(self._finite)
        return bool(self._data.dot(self._data_zero) == 0.0)  # NaN or inf anywhere makes it NaN

    def daqp_data(self) -> tuple[Array, Array, Array, Array, Array]:
        """(H, f, A, b_upper, b_lower) for DAQP: simple bounds on dq first, then the rows."""
        return self.H, self.f, self.G, self._b_upper, self._b_lower

    def rows_of(self, term: Term) -> Any:
        """Where ``term``'s rows are in B and V (:class:`~ccmc.layout.Rows`)."""
        for rows in self.layout.rows:
            if rows.term is term:
                return rows
        raise KeyError(term.name)

    def fingerprint_data(self) -> Array:
        """The loaded step's problem data (B, V, H, f) in one array (a view)."""
        return self._data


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
