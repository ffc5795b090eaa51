"""The exact-or-nothing controller: one constrained least-squares solve per step (Section IV).

One pipeline for every task and backend: the step's stacked problem is loaded
(:class:`~ccmc.problem.StepProblem`: FK of every task frame, every term's rows), solved by the
backend, and the backend's dq is checked by ccmc itself (:mod:`ccmc.checker`), independently
of the solver. Either the step meets every hard constraint and dq is returned, or dq is zero
and the status says why.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ccmc.backends import DEFAULT_BACKEND, make_backend
from ccmc.backends.base import Backend, SolveOutcome
from ccmc.checker import Checked, active_names, check, margins, violations
from ccmc.compiler import CompiledTask, compile_task
from ccmc.errors import InputError, SolverError, unknown_name
from ccmc.kinematics.transforms import Array
from ccmc.problem import StepProblem
from ccmc.result import Status, StepResult
from ccmc.revision import Sealed
from ccmc.robot import Robot
from ccmc.spec.task import TaskSpec, Weights
from ccmc.task_file import Task
from ccmc.terms.base import Violation
from ccmc.values import importance, real_number, real_vector

_UNVERIFIABLE = (
    "the solver's dq is too large to verify the hard constraints to 1e-6 in floating point, or beyond "
    "1e9 (a direction no objective or bound limits: add a joint objective or joint limits)"
)

VERIFY_TOL = 1e-6
"""Hard constraints are checked on the executed dq to this absolute tolerance (mm / rad)."""
MAX_CORRECTIONS = 6
"""Re-solves of a step whose actual motion breaks an exact constraint (an envelope) by more than
its rows allowed for: each tightens those rows by what the motion missed (see
:meth:`ccmc.terms.base.Term.tighten`)."""


class Controller(Sealed):
    """Compiles ``task`` for ``robot`` once; ``step(q, command)`` returns a :class:`StepResult`.

    Either the step meets every hard constraint (checked here, independently of the
    solver) and ``dq`` is returned, or ``dq`` is zero and ``status`` says why. With
    ``raise_errors=True`` faults raise instead (for debugging, never in a control loop).

    A controller may be used from several threads: its steps and setters take turns (a lock
    around each; a step never sees a half-made change). Several controllers of one robot
    each have their own kinematics buffers and run side by side.

    ``compiled_loops=False`` runs the step's data and checks in numpy even with numba
    installed (the same arithmetic; for tests and comparisons). ``fallback``: the backend that
    solves the same stacked problem when ``backend`` fails on a step (its dq is checked all the
    same); None holds such a step as ``solver-error``.
    """

    FIXED = frozenset({"robot", "compiled", "task", "problem"})
    REBUILD = "build a new controller"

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
        compiled_loops: bool = True,
        fallback: str | None = "cvxpy",
        **backend_options: Any,
    ) -> None:
        self._lock = threading.Lock()
        self.robot = robot
        self.compiled: CompiledTask = compile_task(robot, task)
        self.task = self.compiled.task
        self.compile_count = 1
        self.backend: Backend = make_backend(backend, self.compiled, **backend_options)
        self.raise_errors = raise_errors
        self.deadline = deadline
        self.singular_tol = singular_tol
        self.nonlinear_check = nonlinear_check
        self.diagnose_infeasible = diagnose_infeasible
        compiled = self.compiled
        self._revision = (compiled.revision.count, robot.revision.count)
        self.problem = StepProblem(
            compiled.terms, robot.chain.copy(), compiled.frames, compiled.command_frame, robot.limits,
            robot.locked, compiled_loops,
        )  # fmt: skip
        """The step's stacked problem (its own kinematics buffers): what the backend solves."""
        self._zero = np.zeros(robot.n)
        self._exact_terms = [t for t in compiled.constraints if t.exact]
        self.fallback: Backend | None = (
            None if fallback is None or fallback == backend else make_backend(fallback, self.compiled)
        )
        """The backend that solves a step the backend failed on (None: hold it)."""
        self.fallbacks = 0
        """Steps whose backend failed and that the cvxpy reference solved instead."""
        self._loaded: tuple[Array, Array] | None = None
        self.seal()

    # -- settings that may change between steps -------------------------------------------
    @property
    def deadline(self) -> float | None:
        """Time budget of a step (s, > 0, or None): a later step holds position with status 'deadline'."""
        return self._deadline

    @deadline.setter
    def deadline(self, value: float | None) -> None:
        budget = None if value is None else real_number(value, "deadline (s)", low=0.0, high=3600.0)
        if budget == 0.0:
            raise InputError("deadline (s) must be > 0 (or None for no deadline)")
        self._deadline = budget

    @property
    def singular_tol(self) -> float | None:
        """Relative smallest singular value below which a constrained frame is singular (None: no test)."""
        return self._singular_tol

    @singular_tol.setter
    def singular_tol(self, value: float | None) -> None:
        self._singular_tol = None if value is None else real_number(value, "singular_tol", low=0.0, high=1.0)

    @property
    def objective_names(self) -> list[str]:
        return [o.name for o in self.compiled.objectives]

    def set_weights(self, objective: str, weights: Weights) -> None:
        """Set an objective's importance per DOF (H/M/L or numbers); the dimensional scale stays.

        Section IV-A-3: weights change between steps without a rebuild."""
        term: Any = self.compiled.objective(objective)
        value = importance(weights, len(term.weights), f"objective '{objective}'")
        with self._lock:
            term.set_weights(value * term.scale)

    # -- safety envelopes (docs/envelopes.md) ----------------------------------------------
    @property
    def scene_names(self) -> list[str]:
        """The task's scene frames (``scene:``), whose poses :meth:`set_scene_pose` sets."""
        return list(self.compiled.scene)

    @property
    def envelope_names(self) -> list[str]:
        """The task's keep-in and keep-out constraints, which :meth:`set_envelope` changes."""
        return [t.name for t in self.compiled.constraints if hasattr(t, "set_margin")]

    def set_scene_pose(self, frame: str, pose: Any) -> None:
        """Move scene frame ``frame`` (4x4 rigid transform, base coordinates, mm): the regions
        given in it move with it from the next step on (a registration, a tracker)."""
        if frame not in self.compiled.scene:
            raise InputError(unknown_name("scene frame", frame, self.scene_names))
        with self._lock:
            self.compiled.scene[frame].set_pose(pose)

    def set_envelope(self, name: str, *, margin: Any = None, enabled: Any = None, pose: Any = None) -> None:
        """Change keep-in / keep-out constraint ``name`` from the next step on: its ``margin``
        (mm, >= 0), whether it is ``enabled``, its region's own ``pose`` (4x4, in its scene
        frame or the base). Every value is checked before any is applied."""
        term: Any = self.compiled.constraint(name)
        if not hasattr(term, "set_margin"):
            raise InputError(f"constraint '{name}' is not a keep-in or keep-out; envelopes: "
                             f"{', '.join(self.envelope_names) or 'none'}")  # fmt: skip
        with self._lock:
            self._set_envelope(term, margin, enabled, pose)

    @staticmethod
    def _set_envelope(term: Any, margin: Any, enabled: Any, pose: Any) -> None:
        saved = (term.margin, term.enabled, term.rows.placement.pose)
        try:
            if margin is not None:
                term.set_margin(margin)
            if enabled is not None:
                term.set_enabled(enabled)
            if pose is not None:
                term.set_pose(pose)
        except Exception:
            term.rows.margin, term.rows.enabled, term.rows.placement.pose = saved
            raise

    def change_envelopes(self, scene: Mapping[str, Any] | None = None,
                         envelopes: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        """Several changes at once, all or none: ``scene`` maps scene frames to poses (as
        :meth:`set_scene_pose`), ``envelopes`` maps keep-in / keep-out constraints to their
        changes (``margin``, ``enabled``, ``pose``, as :meth:`set_envelope`). On an error
        nothing has changed (the teleop stream's ``scene`` and ``envelopes`` messages)."""
        scene, envelopes = dict(scene or {}), dict(envelopes or {})
        for frame in scene:
            if frame not in self.compiled.scene:
                raise InputError(unknown_name("scene frame", frame, self.scene_names))
        terms: dict[str, Any] = {}
        for name, change in envelopes.items():
            if name not in self.envelope_names:
                raise InputError(unknown_name("envelope", name, self.envelope_names))
            unknown = set(change) - {"margin", "enabled", "pose"}
            if unknown:
                raise InputError(f"envelope '{name}': unknown change '{sorted(unknown)[0]}'; changes: margin, "
                                 "enabled, pose")  # fmt: skip
            terms[name] = self.compiled.constraint(name)
        with self._lock:
            frames = {f: self.compiled.scene[f].pose for f in scene}
            saved = {n: (t.margin, t.enabled, t.rows.placement.pose) for n, t in terms.items()}
            try:
                for frame, pose in scene.items():
                    self.compiled.scene[frame].set_pose(pose)
                for name, change in envelopes.items():
                    self._set_envelope(terms[name], change.get("margin"), change.get("enabled"), change.get("pose"))
            except Exception:
                for frame, pose in frames.items():
                    self.compiled.scene[frame].pose = pose
                for name, (margin, enabled, pose) in saved.items():
                    t = terms[name]
                    t.rows.margin, t.rows.enabled, t.rows.placement.pose = margin, enabled, pose
                raise

    def envelope_state(self) -> dict[str, dict[str, Any]]:
        """What :meth:`change_envelopes` takes, as it is now: ``{"scene": {frame: pose},
        "envelopes": {name: {margin, enabled, pose}}}`` (poses as 4x4 lists); empty for a task
        without envelopes or scene frames. Step logs record it (replay sets it back)."""
        with self._lock:
            out: dict[str, dict[str, Any]] = {}
            if self.compiled.scene:
                out["scene"] = {f: frame.pose.tolist() for f, frame in self.compiled.scene.items()}
            names = self.envelope_names
            if names:
                terms: dict[str, Any] = {n: self.compiled.constraint(n) for n in names}
                out["envelopes"] = {n: {"margin": float(t.margin), "enabled": bool(t.enabled),
                                        "pose": np.asarray(t.rows.placement.pose).tolist()}
                                    for n, t in terms.items()}  # fmt: skip
            return out

    # -- the control step ------------------------------------------------------------------
    def step(self, q: Any, command: Any) -> StepResult:
        """One control cycle: Δq for joint vector ``q`` and command ``dx_d`` (6, command frame).

        Returns a :class:`StepResult` for every input; nothing raises (unless
        ``raise_errors=True``). Steps from several threads take turns.
        """
        t0 = time.perf_counter()
        with self._lock:
            try:
                qv = self.robot.check_q(q)
                cmd = real_vector(command, 6, "command", detail=" [x, y, z, rx, ry, rz] (mm, rad)")
            except Exception as exc:  # InputError, or anything a hostile container raises
                if self.raise_errors:
                    raise
                text = str(exc) if isinstance(exc, InputError) else f"unreadable input: {type(exc).__name__}"
                return self._hold("invalid-input", text, t0)
            try:
                return self._step(qv, cmd, t0)
            except Exception as exc:  # a fault inside the loop never moves the robot
                if self.raise_errors:
                    raise
                return self._hold("solver-error", f"{type(exc).__name__}: {exc}", t0)

    def _load(self, q: Array, cmd: Array) -> str:
        """The step's problem at (q, cmd), laid out again first if a term or the limits changed.
        Returns why it cannot be used ('' if it can)."""
        p = self.problem
        revision = (self.compiled.revision.count, self.robot.revision.count)
        if revision != self._revision:
            self._revision = revision  # before reading: a change while this runs lays out again
            p.relayout(self.robot.limits)
        self._loaded = None
        if not p.load(q, cmd):
            return self._non_finite_kinematics()
        self._loaded = (q, cmd)
        return ""

    def _step(self, q: Array, cmd: Array, t0: float) -> StepResult:
        p = self.problem
        exact = p.exact_names
        corrections = 0
        solve_time = 0.0
        if exact:
            for term in self._exact_terms:
                term.relax()
        while True:
            broken = self._load(q, cmd)
            if broken:
                return self._hold("singular", broken, t0)
            if not p.data_finite():
                return self._hold("invalid-input", self._non_finite_data(), t0)
            ts = time.perf_counter()
            outcome = self.backend.solve(p)
            if outcome.status == "error" and self.fallback is not None:
                self.fallbacks += 1
                outcome = self.fallback.solve(p)
            solve_time += time.perf_counter() - ts
            dq = outcome.dq
            if outcome.status != "optimal" or self.deadline is not None or dq is None:
                held = self._unsolved(outcome, q, t0, solve_time)
                if held is not None:
                    return held
            assert dq is not None
            checked = check(p, q, dq, VERIFY_TOL, self.nonlinear_check or bool(exact), self.singular_tol)
            if checked is None:
                text = "the solver returned a non-finite or wrongly shaped dq"
                return self._hold("solver-error", text, t0, solve_time=solve_time)
            if checked.unverifiable:
                return self._hold("unverified", _UNVERIFIABLE, t0, solve_time=solve_time)
            if checked.violated:
                found = "; ".join(str(v) for v in violations(p, q, checked.dq, VERIFY_TOL))
                text = found or "a row misses its bound by more than 1e-6"
                return self._hold("unverified", f"solver's dq violates hard constraints: {text}", t0,
                                  solve_time=solve_time)  # fmt: skip
            if exact:
                failed = [(n, v) for n, v in checked.nonlinear.items() if v > VERIFY_TOL and n in exact]
                if failed and corrections < MAX_CORRECTIONS:
                    # the linearization lost more than the rows' allowance: tighten those rows by
                    # what the actual motion missed, and solve the step again (the check decides)
                    for name, amount in failed:
                        self.compiled.constraint(name).tighten(amount)
                    corrections += 1
                    continue
                if failed:
                    text = "; ".join(f"'{n}' by {v:.3g} mm" for n, v in failed)
                    return self._hold("unverified", f"the actual motion (FK at q + dq) breaks {text}", t0,
                                      solve_time=solve_time)  # fmt: skip
            if checked.singular is not None:
                return self._hold("singular", checked.singular, t0, solve_time=solve_time)
            return self._result(checked, q, solve_time, t0)

    def _result(self, checked: Checked, q: Array, solve_time: float, t0: float) -> StepResult:
        p = self.problem
        status: Status = "ok"
        message = ""
        if p.outside:
            lo, hi = p.limits
            out = np.flatnonzero(p._limited & ((q < lo) | (q > hi)))
            status = "outside-limits"
            names = ", ".join(self.robot.joint_names[j] for j in out)
            message = f"started outside joint limits ({names}); no joint moves further out"
        if p._outside_sources:
            notes = p.started_outside()
            if notes:
                status = "outside-limits"
                message = "; ".join([message, *notes] if message else notes)
        return StepResult.of_step(
            dq=checked.dq,
            status=status,
            message=message,
            achieved=checked.achieved,
            residuals=checked.residuals,
            active=active_names(p, checked, VERIFY_TOL),
            nonlinear=checked.nonlinear,
            solve_time=solve_time,
            step_time=time.perf_counter() - t0,
        )

    def _unsolved(self, outcome: SolveOutcome, q: Array, t0: float, solve_time: float) -> StepResult | None:
        """The held result of a late step or a solve without a usable dq (None: dq is usable)."""
        if self.deadline is not None and time.perf_counter() - t0 > self.deadline:
            late = (time.perf_counter() - t0) * 1e3
            text = f"step took {late:.3f} ms, budget {self.deadline * 1e3:.3f} ms; hold position"
            return self._hold("deadline", text, t0, solve_time=solve_time)
        if outcome.status == "infeasible":
            blocking = self._diagnose(6, q) if self.diagnose_infeasible else []
            msg = "no motion meets every hard constraint"
            if blocking:
                msg += "; blocking: " + "; ".join(blocking)
            return self._hold("infeasible", msg, t0, blocking=tuple(blocking), solve_time=solve_time)
        if outcome.status != "optimal" or outcome.dq is None:
            if self.raise_errors:
                raise SolverError(outcome.detail)
            text = outcome.detail or "the solver returned no solution"
            return self._hold("solver-error", text, t0, solve_time=solve_time)
        return None

    def _non_finite_kinematics(self) -> str:
        p = self.problem
        for i, f in enumerate(p.frames):
            if not (np.isfinite(p.poses[i]).all() and np.isfinite(p.J[p.layout.frame_rows(f)]).all()):
                return f"kinematics of frame '{f}' are not finite at this q"
        return "the kinematics are not finite at this q"

    def _non_finite_data(self) -> str:
        p = self.problem
        for rows in p.layout.rows:
            parts = [p.B[rows.b], p.V[rows.v]] + ([p.V[rows.eps : rows.eps + 1]] if rows.eps >= 0 else [])
            if not all(np.isfinite(x).all() for x in parts):
                return f"the problem data of '{rows.term.name}' are not finite this step; hold position"
        return "the step's problem data are not finite (a bound, weight or limit); hold position"

    # -- what else a caller may ask of the last step ----------------------------------------
    def diagnose(self, max_rows: int = 6) -> list[str]:
        """For the last loaded (infeasible) step: the hard-constraint rows that conflict, with
        amounts, largest conflict first: ``joint-limits d3 upper: needs 100.5 mm, limit 100 mm``.

        Re-solves an elastic copy (a slack per row, minimize their sum) to find a conflicting
        set of rows, then, for each of them, how far that row alone would have to give way.
        """
        with self._lock:
            if self._loaded is None:
                return []
            return self._diagnose(max_rows, self._loaded[0])

    def _diagnose(self, max_rows: int, q: Array) -> list[str]:
        from ccmc.diagnose import diagnose

        return diagnose(self.compiled, self.problem, q, max_rows)

    def violations(self, q: Any, command: Any, dq: Any, joints: bool = True) -> list[Violation]:
        """The hard-constraint rows ``dq`` would violate at (q, command), in words, beyond 1e-6
        (``joints=False``: joint limits and locks left out): to audit another controller's steps."""
        with self._lock:
            qv = self._load_checked(q, command)
            d = real_vector(dq, self.robot.n, "dq")
            found = violations(self.problem, qv, d, VERIFY_TOL)
            if joints:
                return found
            boxes = {name for rows in self.problem.layout.box for name in self.problem.layout.blocks[rows.index].names}
            return [v for v in found if v.row not in boxes]

    def margins(self, q: Any, command: Any, dq: Any) -> dict[str, float]:
        """Per hard constraint (term name), the smallest slack of its rows if ``dq`` is executed
        at (q, command): mm or rad, linearized as the step's check is, negative when violated
        (joint limits and locks included). For audits and sweeps; a step does not compute it."""
        with self._lock:
            self._load_checked(q, command)
            d = real_vector(dq, self.robot.n, "dq")
            return margins(self.problem, d)

    def clearances(self, q: Any) -> dict[str, float]:
        """Per keep-in / keep-out constraint, the exact clearance (mm) at joints ``q`` of its
        part from its region's boundary on the allowed side, less the part's radius: the
        distance its margin is measured against (negative: past the boundary). Disabled
        envelopes give inf. For audits, plots and sweeps; a step does not compute it."""
        with self._lock:
            self._load_checked(q, np.zeros(6))
            out: dict[str, float] = {}
            for name in self.envelope_names:
                rows: Any = self.compiled.constraint(name).rows
                out[name] = float(min(rows.clearance))
            return out

    def _load_checked(self, q: Any, command: Any) -> Array:
        """Load the step's problem at (q, command) for an audit (under the lock); the checked q.
        InputError for bad input or kinematics that are not finite."""
        qv = self.robot.check_q(q)
        broken = self._load(qv, real_vector(command, 6, "command"))
        if broken:
            raise InputError(broken)
        return qv

    def load(self, q: Any, command: Any) -> StepProblem:
        """The stacked problem of a step at (q, command), loaded, with the cvxpy problem's
        Parameters set from it: to look at (or solve) what a step would solve. InputError for
        bad input or kinematics that are not finite."""
        with self._lock:
            qv = self.robot.check_q(q)
            cmd = real_vector(command, 6, "command", detail=" [x, y, z, rx, ry, rz] (mm, rad)")
            broken = self._load(qv, cmd)
            if broken:
                raise InputError(broken)
            self.compiled.set_parameters(self.problem)
            return self.problem

    def sync_terms(self) -> None:
        """Set the cvxpy problem's Parameters to the last loaded step's data (the fast backends
        do not; the cvxpy backend and the diagnosis do it themselves)."""
        with self._lock:
            if self._loaded is not None:
                self.compiled.set_parameters(self.problem)

    def fingerprint(self) -> str:
        """SHA-256 of the last loaded step's problem data (B, V, H, f): what the solver saw."""
        with self._lock:
            return hashlib.sha256(np.ascontiguousarray(self.problem.fingerprint_data()).tobytes()).hexdigest()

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
