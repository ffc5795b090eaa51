"""The exact-or-nothing controller: one constrained least-squares solve per step (Section IV)."""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg.lapack import dgesdd as _gesdd

from ccmc import kernels
from ccmc.backends import DEFAULT_BACKEND, make_backend
from ccmc.backends.base import CLARABEL_SETTINGS, SolveOutcome
from ccmc.compiler import CompiledTask, compile_task
from ccmc.errors import InputError, SolverError
from ccmc.fused import FusedTask, UnfusedError, unfused_reason
from ccmc.kinematics.transforms import Array, pose_displacement
from ccmc.result import Status, StepResult
from ccmc.robot import Robot
from ccmc.spec.task import IMPORTANCE, TaskSpec, Weights
from ccmc.task import Task
from ccmc.terms import NormConstraint, RowsConstraint, StepState


def singular_values(A: Array) -> Array:
    """Singular values of a small matrix, largest first (LAPACK's dgesdd without the numpy layers)."""
    s, info = _gesdd(A, compute_uv=0)[1::2]
    if info != 0:
        return np.asarray(np.linalg.svd(A, compute_uv=False), dtype=float)
    return np.asarray(s, dtype=float)


_UNVERIFIABLE = (
    "the solver's dq is too large to verify the hard constraints to 1e-6 in floating point "
    "(a direction no objective or bound limits: add a joint objective or joint limits)"
)

VERIFY_TOL = 1e-6
"""Hard constraints are checked on the executed dq to this absolute tolerance (mm / rad)."""


class Controller:
    """Compiles ``task`` for ``robot`` once; ``step(q, command)`` returns a :class:`StepResult`.

    Either the step meets every hard constraint (checked here, independently of the
    solver) and ``dq`` is returned, or ``dq`` is zero and ``status`` says why. With
    ``raise_errors=True`` faults raise instead (for debugging, never in a control loop).
    """

    def __init__(
        self,
        robot: Robot,
        task: Task | TaskSpec,
        backend: str = DEFAULT_BACKEND,
        *,
        raise_errors: bool = False,
        deadline: float | None = None,
        singular_tol: float | None = 1e-9,
        nonlinear_check: bool = True,
        diagnose_infeasible: bool = True,
        fused: bool = True,
        compiled_loops: bool = True,
        **backend_options: Any,
    ) -> None:
        self.robot = robot
        self.compiled: CompiledTask = compile_task(robot, task)
        self.task = self.compiled.task
        self.compile_count = 1
        self.backend = make_backend(backend, self.compiled, **backend_options)
        self.raise_errors = raise_errors
        self._zero = np.zeros(robot.n)
        self._frames = self.compiled.frames
        self._eye = np.eye(robot.n)
        self.deadline = deadline
        """Time budget of a step (s): a later step holds position with status 'deadline'."""
        self.singular_tol = singular_tol
        self.nonlinear_check = nonlinear_check
        self.diagnose_infeasible = diagnose_infeasible
        self._free = np.flatnonzero(~robot.locked)
        dofs: dict[str, set[int]] = {}
        for con in self.compiled.constraints:
            rows = getattr(con, "rows", None)
            if con.frame != "joints" and rows is not None:
                # rows that are not DOF of the frame (rcm, upright) are checked by FK, not by rank
                frame_dofs = rows.dofs if getattr(rows, "frame_dofs", True) else rows.dofs[:0]
                dofs.setdefault(con.frame, set()).update(int(d) for d in frame_dofs)
        # rank is checked where it can be full: constrained rows no more than free joints
        self._constrained_dofs = {
            f: np.array(sorted(d)) for f, d in dofs.items() if 0 < len(d) <= len(self._free)
        }
        self._constraint_frames = tuple(sorted(dofs))
        # flat indices of the constrained rows x free columns in a frame's (6, n) Jacobian
        self._rank_index = {
            f: (d[:, None] * robot.n + self._free[None, :]) for f, d in self._constrained_dofs.items()
        }
        self._linear_terms = [c for c in self.compiled.constraints if isinstance(c, RowsConstraint | NormConstraint)]
        """The constraints whose rows the unverifiable-dq check reads (per-term path)."""
        self._last: tuple[Array, Array] | None = None
        self.fallbacks = 0
        """Fast-path steps whose solve failed and were solved by the per-term form instead."""
        self.fused: FusedTask | None = None
        """The fast path's stacked data, when the task and backend take it (``fused=False``: never)."""
        self.unfused_reason = "" if fused else "fused=False"
        if fused:
            self.unfused_reason = unfused_reason(self.compiled) or (
                "" if self.backend.fuses else f"backend '{self.backend.name}' has no fused form"
            )
            if not self.unfused_reason:
                self.fused = FusedTask(self.compiled, compiled_loops)

    # -- weights (Section IV-A-3: changed between steps without a rebuild) -----------------
    @property
    def objective_names(self) -> list[str]:
        return [o.name for o in self.compiled.objectives]

    def set_weights(self, objective: str, weights: Weights) -> None:
        """Set an objective's importance per DOF (H/M/L or numbers); the dimensional scale stays."""
        term = self.compiled.objective(objective)
        k = len(term.weights)
        raw: list[Any]
        if (isinstance(weights, str) and weights not in IMPORTANCE) or isinstance(weights, list | tuple | np.ndarray):
            raw = list(weights)
        else:
            raw = [weights] * k
        try:
            importance = np.array([IMPORTANCE[v] if isinstance(v, str) else float(v) for v in raw])
        except (KeyError, ValueError, TypeError):
            raise InputError(f"weights must be H, M, L or numbers, got {weights!r}") from None
        if importance.shape != (k,) or np.any(importance < 0) or not np.all(np.isfinite(importance)):
            raise InputError(f"objective '{objective}' needs {k} finite weights >= 0, got {weights!r}")
        term.set_weights(importance * term.scale)

    # -- the control step ------------------------------------------------------------------
    def step(self, q: Any, command: Any) -> StepResult:
        """One control cycle: Δq for joint vector ``q`` and command ``dx_d`` (6, command frame)."""
        t0 = time.perf_counter()
        try:
            qv = self.robot.check_q(q)
            cmd = self._check_command(command)
        except InputError as exc:
            if self.raise_errors:
                raise
            return self._hold("invalid-input", str(exc), t0)
        try:
            if self.fused is not None and self.backend.fuses:
                try:
                    return self._step_fused(self.fused, qv, cmd, t0)
                except UnfusedError as exc:  # a term changed to one without a fused form: per-term from now on
                    self.fused = None
                    self.unfused_reason = str(exc)
            return self._step(qv, cmd, t0)
        except Exception as exc:  # a fault inside the loop never moves the robot
            if self.raise_errors:
                raise
            return self._hold("solver-error", f"{type(exc).__name__}: {exc}", t0)

    def _check_command(self, command: Any) -> Array:
        try:
            cmd = np.asarray(command, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"command must be 6 numbers [x, y, z, rx, ry, rz], got {command!r}") from None
        if cmd.shape != (6,):
            raise InputError(f"command must be 6 numbers [x, y, z, rx, ry, rz] (mm, rad), got shape {cmd.shape}")
        # a float sum in Python is finite when every entry is; when it is not, look closer
        if not math.isfinite(sum(cmd.tolist())) and not np.isfinite(cmd).all():
            raise InputError("command must be finite")
        return cmd

    def state(self, q: Array, command: Array) -> StepState:
        """Kinematics of every frame the task uses, from one FK pass."""
        chain = self.robot.chain
        chain.update(q)
        poses: dict[str, Array] = {}
        jacobians: dict[str, Array] = {"joints": self._eye}
        for f in self._frames:
            jacobians[f] = chain.frame_jacobian(f)
            poses[f] = chain.frame_pose(f)
        return StepState(
            q=q,
            command=command,
            command_frame=self.compiled.command_frame,
            poses=poses,
            jacobians=jacobians,
            lower=self.robot.lower,
            upper=self.robot.upper,
        )

    def _step(self, q: Array, cmd: Array, t0: float) -> StepResult:
        state = self.state(q, cmd)
        broken = self._non_finite(state)
        if broken:
            return self._hold("singular", broken, t0)
        self.compiled.update(state)
        outside = [j for jl in self.compiled.joint_limits for j in jl.outside(state)]
        ts = time.perf_counter()
        outcome = self.backend.solve()
        solve_time = time.perf_counter() - ts
        held = self._unsolved(outcome, t0, solve_time)
        if held is not None:
            return held
        dq = outcome.dq
        assert dq is not None
        for jl in self.compiled.joint_limits:
            dq = jl.clip(dq)
        rows = [c.G_value if isinstance(c, RowsConstraint) else c.J_value for c in self._linear_terms]
        gmax = max((float(np.abs(G).max()) for G in rows if G.size), default=0.0)
        if kernels.unverifiable(gmax, float(np.abs(dq).sum()), self.robot.n, VERIFY_TOL):
            return self._hold("unverified", _UNVERIFIABLE, t0, solve_time=solve_time)
        violations = [v for con in self.compiled.constraints for v in con.violations(dq, VERIFY_TOL)]
        if violations:
            text = "; ".join(str(v) for v in violations)
            return self._hold("unverified", f"solver's dq violates hard constraints: {text}", t0, solve_time=solve_time)
        nonlinear = self.nonlinear_residual(state, dq) if self.nonlinear_check else {}
        singular = self._singular(state.jacobians.__getitem__, nonlinear)
        if singular:
            return self._hold("singular", singular, t0, solve_time=solve_time)
        status: Status = "outside-limits" if outside else "ok"
        message = f"started outside joint limits ({', '.join(outside)}); no joint moves further out" if outside else ""
        achieved = state.jacobians[state.command_frame] @ dq
        return StepResult(
            dq=dq,
            status=status,
            message=message,
            achieved=achieved,
            residuals={o.name: o.residual(dq) for o in self.compiled.objectives},
            active=tuple(r for con in self.compiled.constraints for r in con.active(dq, VERIFY_TOL)),
            nonlinear=nonlinear,
            solve_time=solve_time,
            step_time=time.perf_counter() - t0,
        )

    def _unsolved(
        self,
        outcome: SolveOutcome,
        t0: float,
        solve_time: float,
        before_diagnosis: Callable[[], object] | None = None,
        finite: bool = True,
    ) -> StepResult | None:
        """The held result of a late step or a solve without a usable dq (None: dq is usable).

        ``finite``: also check that dq is finite (the fast path's checks do it themselves).
        """
        if self.deadline is not None and time.perf_counter() - t0 > self.deadline:
            late = (time.perf_counter() - t0) * 1e3
            text = f"step took {late:.3f} ms, budget {self.deadline * 1e3:.3f} ms; hold position"
            return self._hold("deadline", text, t0, solve_time=solve_time)
        if outcome.status == "infeasible":
            if before_diagnosis is not None:
                before_diagnosis()
            blocking = self.diagnose() if self.diagnose_infeasible else []
            msg = "no motion meets every hard constraint"
            if blocking:
                msg += "; blocking: " + "; ".join(blocking)
            return self._hold("infeasible", msg, t0, blocking=tuple(blocking), solve_time=solve_time)
        if outcome.status != "optimal" or outcome.dq is None:
            if self.raise_errors:
                raise SolverError(outcome.detail)
            text = outcome.detail or "the solver returned no solution"
            return self._hold("solver-error", text, t0, solve_time=solve_time)
        dq = outcome.dq
        if dq.shape != (self.robot.n,) or (finite and not np.isfinite(dq).all()):
            text = "the solver returned a non-finite or wrongly shaped dq"
            return self._hold("solver-error", text, t0, solve_time=solve_time)
        return None

    def _step_fused(self, fz: FusedTask, q: Array, cmd: Array, t0: float) -> StepResult:
        """:meth:`_step` on the fast path's stacked arrays: the same checks and statuses.

        Rare outcomes (infeasible, unverified, outside limits, a broken nonlinear check) also
        set the terms' Parameters, so that their messages and the diagnosis read this step.
        """
        self._last = None
        if not fz.load(q, cmd):
            return self._hold("singular", self._non_finite(self.state(q, cmd)), t0)
        self._last = (q, cmd)
        ts = time.perf_counter()
        outcome = self.backend.solve_fused(fz)
        if outcome.status == "error":
            # the per-term form (the reference's data) decides where the fast form fails
            self._terms_state(fz, q, cmd)
            outcome = self.backend.solve()
            self.fallbacks += 1
        solve_time = time.perf_counter() - ts
        dq = outcome.dq
        if outcome.status != "optimal" or self.deadline is not None or dq is None or dq.shape != self._zero.shape:
            held = self._unsolved(outcome, t0, solve_time, lambda: self._terms_state(fz, q, cmd), finite=False)
            if held is not None:
                return held
        assert dq is not None
        checked = fz.after(dq, VERIFY_TOL, self.nonlinear_check, self.singular_tol)
        if checked is None:
            text = "the solver returned a non-finite or wrongly shaped dq"
            return self._hold("solver-error", text, t0, solve_time=solve_time)
        dq = checked.dq
        if checked.unverifiable:
            return self._hold("unverified", _UNVERIFIABLE, t0, solve_time=solve_time)
        if checked.violated:
            self._terms_state(fz, q, cmd)
            found = [str(v) for con in self.compiled.constraints for v in con.violations(dq, VERIFY_TOL)]
            text = "; ".join(found) or "a row misses its bound by more than 1e-6"
            return self._hold("unverified", f"solver's dq violates hard constraints: {text}", t0, solve_time=solve_time)
        nonlinear = checked.nonlinear
        if checked.singular is not None or (
            (checked.active_rows is None or fz.cones)  # the compiled test covers row terms' frames
            and self.singular_tol is not None
            and nonlinear
            and max(nonlinear.values()) > VERIFY_TOL
        ):
            singular = self._singular(lambda f: fz.J[fz.frame_rows(f)], nonlinear)
            if singular:
                return self._hold("singular", singular, t0, solve_time=solve_time)
        message = ""
        status: Status = "ok"
        if fz.outside:
            state = self._terms_state(fz, q, cmd)
            outside = [j for jl in self.compiled.joint_limits for j in jl.outside(state)]
            status = "outside-limits"
            message = f"started outside joint limits ({', '.join(outside)}); no joint moves further out"
        return StepResult.of_step(
            dq,
            status,
            message,
            checked.achieved,
            checked.residuals,
            fz.active(checked.slack, dq, VERIFY_TOL, checked.active_rows),
            nonlinear,
            solve_time,
            time.perf_counter() - t0,
        )

    def sync_terms(self) -> None:
        """Set the terms' Parameters to the last step's values.

        The fast path computes a step from its stacked arrays and leaves the terms' own
        values (``term.h_value``, the cvxpy Parameters) as they were; the per-term path sets
        them every step. Call this to read them (the step log's fingerprint does).
        """
        if self.fused is not None and self._last is not None:
            # the reference kinematics (Chain), so that the values match the per-term path's bits
            self.compiled.update(self.state(*self._last))
            self._last = None

    def _terms_state(self, fz: FusedTask, q: Array, cmd: Array) -> StepState:
        """This step's StepState from the fast path's buffers, with every term updated from it."""
        J = fz.J
        state = StepState(
            q=q,
            command=cmd,
            command_frame=self.compiled.command_frame,
            poses={f: fz.poses[i].copy() for i, f in enumerate(fz.frames)},
            jacobians={"joints": self._eye, **{f: J[6 * i : 6 * i + 6].copy() for i, f in enumerate(fz.frames)}},
            lower=self.robot.lower,
            upper=self.robot.upper,
        )
        self.compiled.update(state)
        return state

    def _non_finite(self, state: StepState) -> str:
        """Why the kinematics at this q cannot be used ('' if they can)."""
        for f in self._frames:
            if not (np.all(np.isfinite(state.jacobians[f])) and np.all(np.isfinite(state.poses[f]))):
                return f"kinematics of frame '{f}' are not finite at this q"
        return ""

    def _singular(self, jacobian: Callable[[str], Array], nonlinear: dict[str, float]) -> str:
        """Why the step's hard constraints cannot be verified ('' if they can).

        A frame whose constrained rows lose rank on the free joints is singular: the linear
        model misses motion there. That matters when the actual motion (FK after q + dq)
        breaks a hard constraint of the frame: then the linearized check says nothing and the
        robot does not move. A singular frame whose constraints hold (a mechanical RCM, say)
        is fine. ``jacobian(frame)`` gives the frame's body Jacobian at this step.
        """
        if self.singular_tol is None or not nonlinear:
            return ""
        broken = {con.frame: con.name for con in self.compiled.constraints if nonlinear.get(con.name, 0.0) > VERIFY_TOL}
        for f, name in broken.items():
            index = self._rank_index.get(f)
            if index is None:
                continue
            sv = singular_values(jacobian(f).take(index))
            if sv[-1] <= self.singular_tol * max(1.0, float(sv[0])):
                return (
                    f"frame '{f}' is singular for its constrained DOF (smallest singular value {sv[-1]:.3g}) "
                    f"and the actual motion breaks '{name}' by {nonlinear[name]:.3g}: the hard constraints "
                    "cannot be verified"
                )
        return ""

    def nonlinear_residual(self, state: StepState, dq: Array) -> dict[str, float]:
        """Per hard constraint: how far the motion q + dq actually violates it (FK, not J dq).

        The linearization error of the step, in the constraint's units (mm / rad); 0 where
        the constraint holds. Large values say the steps are too large for the linear model.
        """
        chain = self.robot.chain
        chain.update(state.q + dq)
        moved = {f: pose_displacement(state.poses[f], chain.frame_pose(f)) for f in self._constraint_frames}
        return {
            con.name: (con.nonlinear_violation(moved[con.frame]) if con.frame in moved else 0.0)
            for con in self.compiled.constraints
        }

    def diagnose(self, max_rows: int = 6) -> list[str]:
        """For the current (infeasible) step: the hard-constraint rows that conflict, with amounts.

        Re-solves an elastic copy (a slack per row, minimize their sum) to find a conflicting
        set of rows, then, for each of them, how far that row alone would have to give way:
        ``joint-limits d3 upper: needs 100.5 mm, limit 100 mm``. Largest conflict first.
        """
        import cvxpy as cp

        elastic = self.compiled.elastic()

        def solve() -> bool:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    elastic.problem.solve(solver=cp.CLARABEL, **CLARABEL_SETTINGS)
            except (cp.SolverError, ValueError, ArithmeticError):
                return False
            return elastic.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and elastic.dq.value is not None

        # elastic filter: rows that need slack join the conflict set and become hard, until
        # the elastic problem itself is infeasible; the set then holds a conflict of the rows
        hard: list[tuple[int, int]] = []
        conflict: list[tuple[float, int, int]] = []
        for _ in range(max_rows):
            elastic.caps(None, hard=hard)
            if not solve():
                break
            found = []
            for k, (_, slack, _, _) in enumerate(elastic.rows):
                values = np.atleast_1d(np.asarray(slack.value, dtype=float))
                found += [(float(values[i]), k, int(i)) for i in np.flatnonzero(values > 1e-7)]
            if not found:
                break
            found.sort(key=lambda item: -item[0])
            conflict += found
            hard += [(k, i) for _, k, i in found]
        out = []
        for _, k, i in conflict[:max_rows]:
            con, slack, _, names = elastic.rows[k]
            elastic.caps((k, i))
            if solve():
                alone = float(np.atleast_1d(np.asarray(slack.value, dtype=float))[i])
                dq = np.asarray(elastic.dq.value, dtype=float)
                out.append(f"{names[i]}: {con.describe_slack(i, alone, dq)}")
            else:
                out.append(f"{names[i]}: in conflict (relaxing it alone is not enough)")
        elastic.caps(None)
        if len(conflict) > max_rows:
            out.append(f"... and {len(conflict) - max_rows} more rows")
        return out

    def _hold(
        self,
        status: Status,
        message: str,
        t0: float,
        *,
        blocking: tuple[str, ...] = (),
        solve_time: float = 0.0,
    ) -> StepResult:
        return StepResult(
            dq=self._zero.copy(),
            status=status,
            message=message,
            blocking=blocking,
            solve_time=solve_time,
            step_time=time.perf_counter() - t0,
        )
