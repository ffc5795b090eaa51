"""Compile a task with a robot into one parametrized cvxpy problem (eq. 18-20), once.

The problem is built when the task or robot changes (the paper's RC_RECOMPUTE) and its
Parameters are refreshed every control step (RC_UPDATE). The spec is resolved here:
frames and DOF names checked against the robot, weights to numbers (eq. 21), targets and
bounds to per-step functions, ``when`` against the robot's redundancy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from ccmc import compiler_section6 as section6
from ccmc.errors import CompileError, InputError, SpecError, SpecIssue, did_you_mean
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_WEIGHT
from ccmc.revision import Revision
from ccmc.robot import Robot
from ccmc.spec.loader import format_path
from ccmc.spec.quantity import parse_quantity
from ccmc.spec.task import (
    CARTESIAN_DOFS,
    DIMENSION_SCALE,
    Dofs,
    IntervalSpec,
    JointLimitsSpec,
    LinearSpec,
    NormSpec,
    ObjectiveSpec,
    PolygonSpec,
    RcmSpec,
    Relative,
    TaskSpec,
    UprightObjectiveSpec,
    UprightSpec,
)
from ccmc.task import Task
from ccmc.terms import (
    ConstraintTerm,
    FrameObjective,
    FrameRows,
    IntervalConstraint,
    JointLimits,
    JointLock,
    LinearConstraint,
    NormConstraint,
    PolygonConstraint,
    StepState,
)
from ccmc.terms.frame import BoundFn, constant_bound, negated, relative_bound
from ccmc.values import importance

PathKey = tuple[str | int, ...]

OBJECTIVE_SCALE = 1e6
"""The compiled objective is the weighted least-squares cost times this constant: the same
minimizer, but costs of Table I's size (weights ~ pi/180 and 0.1 pi/180: ~1e-6 per step, and
far less with tuned-down weights) are then well above the solvers' regularization (Clarabel's
static 1e-8) and absolute tolerances, so interior-point answers agree with an exact
active-set solve to ~1e-8 at default tolerances instead of drifting by up to millimetres in
nearly free joint directions."""


@dataclass
class CompiledTask:
    """A task compiled for one robot: the variable dq, the terms, the cvxpy problem."""

    robot: Robot
    task: Task
    dq: cp.Variable
    objectives: list[FrameObjective]
    constraints: list[ConstraintTerm]
    problem: cp.Problem
    frames: tuple[str, ...]
    command_frame: str
    joint_limits: list[JointLimits] = field(default_factory=list)
    _elastic: ElasticProblem | None = None
    revision: Revision = field(default_factory=Revision)
    """Counts changes of the terms' weights and bounds (each term bumps it when one is assigned)."""

    def __post_init__(self) -> None:
        for term in (*self.objectives, *self.constraints):
            term.revision = self.revision
            term.seal()

    def update(self, state: StepState) -> None:
        """Set every Parameter for this step (no cvxpy object is created)."""
        for term in self.objectives:
            term.update(state)
        for con in self.constraints:
            con.update(state)

    def objective(self, name: str) -> FrameObjective:
        for term in self.objectives:
            if term.name == name:
                return term
        from ccmc.errors import InputError, unknown_name

        raise InputError(unknown_name("objective", name, [t.name for t in self.objectives]))

    def constraint(self, name: str) -> ConstraintTerm:
        """The constraint term ``name`` (e.g. to move an rcm port: ``.set_port([x, y, z])``)."""
        for con in self.constraints:
            if con.name == name:
                return con
        from ccmc.errors import InputError, unknown_name

        raise InputError(unknown_name("constraint", name, [c.name for c in self.constraints]))

    def elastic(self) -> ElasticProblem:
        """The elastic copy: every hard-constraint row gets a capped slack; minimize their sum.

        It shares the Parameters of the main problem, so it needs no update of its own; it
        is built on the first infeasible step, once.
        """
        if self._elastic is None:
            self._elastic = ElasticProblem(self)
        return self._elastic


ELASTIC_FREE = 1e6
"""Cap of a slack that is free to grow (mm or rad): far beyond any step a robot could take."""


class ElasticProblem:
    """The hard constraints with one slack per row, ``0 <= s <= cap`` (cap a Parameter).

    With every cap free, the minimum total slack names a set of rows that conflict; with one
    row's cap free and the rest zero, it tells how far that row alone would have to move.
    """

    def __init__(self, compiled: CompiledTask) -> None:
        cons: list[cp.Constraint] = []
        total: Any = 0
        self.rows: list[tuple[ConstraintTerm, cp.Variable, cp.Parameter, list[str]]] = []
        for con in compiled.constraints:
            c, slack, names = con.build_elastic(compiled.dq)
            cap = cp.Parameter(len(names), nonneg=True, name=f"cap_{len(self.rows)}")
            cap.value = np.full(len(names), ELASTIC_FREE)
            cons += [*c, slack <= cap]
            total = total + cp.sum(slack)
            self.rows.append((con, slack, cap, names))
        regular = sum((t.build(compiled.dq) for t in compiled.objectives), start=cp.Constant(0.0))
        self.problem = cp.Problem(cp.Minimize(total + 1e-6 * regular), cons)
        self.dq = compiled.dq

    def caps(self, only: tuple[int, int] | None = None, hard: list[tuple[int, int]] | None = None) -> None:
        """Free every slack but those in ``hard`` (``only=None``), or free just row ``only``.

        Rows are ``(term index, row index)`` pairs.
        """
        for k, (_, _, cap, names) in enumerate(self.rows):
            value = np.full(len(names), ELASTIC_FREE if only is None else 0.0)
            if only is not None and only[0] == k:
                value[only[1]] = ELASTIC_FREE
            for hk, hi in hard or ():
                if hk == k:
                    value[hi] = 0.0
            cap.value = value


class _Resolver:
    """Turns spec fields into numbers, collecting located errors."""

    def __init__(self, robot: Robot, task: Task) -> None:
        self.robot = robot
        self.task = task
        self.issues: list[SpecIssue] = []

    def error(self, path: PathKey, message: str) -> None:
        if self.task.source is not None:
            self.issues.append(self.task.source.issue(path, message))
        else:
            self.issues.append(SpecIssue("<task>", 0, 0, format_path(path), message))

    def frame(self, frame: str, path: PathKey) -> bool:
        if frame == "joints" or frame in self.robot.frames:
            return True
        choices = [*self.robot.frames, "joints"]
        self.error(
            path,
            f"frame '{frame}' does not exist on robot '{self.robot.name}'{did_you_mean(frame, choices)}; "
            f"frames: {', '.join(choices)}",
        )
        return False

    def dof_names(self, frame: str) -> tuple[str, ...]:
        return self.robot.joint_names if frame == "joints" else CARTESIAN_DOFS

    def units(self, frame: str) -> list[str]:
        if frame == "joints":
            return ["mm" if p else "rad" for p in self.robot.prismatic]
        return ["mm", "mm", "mm", "rad", "rad", "rad"]

    def dofs(self, dofs: Dofs, frame: str, path: PathKey) -> tuple[np.ndarray, list[str]] | None:
        names = self.dof_names(frame)
        if dofs is None:
            return np.arange(len(names)), list(names)
        given = dofs.replace(",", " ").split() if isinstance(dofs, str) else list(dofs)
        if not given:
            self.error(path, "dofs is empty; list e.g. [x, y]")
            return None
        index = []
        for d in given:
            if d not in names:
                what = "joint" if frame == "joints" else "DOF"
                self.error(path, f"unknown {what} '{d}'{did_you_mean(d, names)}; choose from {', '.join(names)}")
                return None
            if names.index(d) in index:
                self.error(path, f"DOF '{d}' is listed twice")
                return None
            index.append(names.index(d))
        return np.array(index, dtype=np.intp), given

    def weights(self, spec: ObjectiveSpec, path: PathKey) -> Array | None:
        try:
            value = importance(spec.weights, len(self.dof_names(spec.frame)), spec.frame)
        except InputError as exc:
            self.error((*path, "weights"), str(exc))
            return None
        scale = self.scale(spec.frame, spec.scale, (*path, "scale"))
        if scale is None:
            return None
        if np.any(value * scale > MAX_WEIGHT):
            self.error((*path, "scale"), f"importance x scale must be at most {MAX_WEIGHT:g}; use a smaller scale")
            return None
        return value * scale

    def scale(self, frame: str, scale: float | list[float] | None, path: PathKey) -> Array | None:
        k = len(self.dof_names(frame))
        if scale is None:
            if frame == "joints":
                return np.where(self.robot.prismatic, DIMENSION_SCALE, 1.0)
            return np.array([DIMENSION_SCALE] * 3 + [1.0] * 3)
        arr = np.full(k, float(scale)) if isinstance(scale, int | float) else np.asarray(scale, dtype=float)
        if arr.shape != (k,) or not np.all((arr >= 0) & (arr <= MAX_WEIGHT)):
            self.error(path, f"scale must be one number or {k} numbers in [0, {MAX_WEIGHT:g}]")
            return None
        return arr

    def target(self, spec: Any, path: PathKey, size: int) -> tuple[str, Array | None] | None:
        target = spec.target
        frame = spec.frame
        command = self.task.spec.command
        if target is None:
            return ("command" if frame == command else "zero"), None
        if isinstance(target, list):
            if len(target) != size:
                self.error((*path, "target"), f"a constant target for {frame} needs {size} numbers, got {len(target)}")
                return None
            return "constant", np.asarray(target, dtype=float)
        if frame == "joints" and target != "zero":
            self.error(
                (*path, "target"),
                f"target '{target}' needs a Cartesian frame; joint-space targets are zero or a constant",
            )
            return None
        if target == "carried" and frame == command:
            return "command", None
        return target, None

    def bound(self, bound: Any, frame: str, dof_index: Array, path: PathKey) -> BoundFn | None:
        try:
            return self._bound(bound, frame, dof_index, path)
        except InputError as exc:  # a value the Bound refuses
            self.error(path, str(exc))
            return None

    def _bound(self, bound: Any, frame: str, dof_index: Array, path: PathKey) -> BoundFn | None:
        units = [self.units(frame)[i] for i in dof_index]
        k = len(dof_index)
        if isinstance(bound, Relative):
            if frame == "joints":
                self.error(path, "a relative bound needs a Cartesian frame (it scales with |dx_d|)")
                return None
            of = bound.of
            if of is None:
                kinds = {u for u in units}
                if len(kinds) > 1:
                    self.error(
                        path, "relative bound over translation and rotation DOF: say of: translation, rotation or all"
                    )
                    return None
                of = "translation" if kinds == {"mm"} else "rotation"
            return relative_bound(bound.relative, of, k)
        if isinstance(bound, list):
            if len(bound) != k:
                self.error(path, f"{len(bound)} bounds for {k} DOF")
                return None
            values = []
            for i, (b, u) in enumerate(zip(bound, units, strict=True)):
                if isinstance(b, Relative):
                    self.error((*path, i), "relative bounds cannot be mixed into a list; use one relative bound")
                    return None
                v = self._number(b, u, (*path, i))
                if v is None:
                    return None
                values.append(v)
            return constant_bound(np.array(values))
        if isinstance(bound, str) and len(set(units)) > 1:
            self.error(path, "a bound with a unit covers DOF of one kind; split translation and rotation")
            return None
        v = self._number(bound, units[0], path)
        return None if v is None else constant_bound(np.full(k, v))

    def _number(self, value: float | str, unit: str, path: PathKey) -> float | None:
        try:
            return parse_quantity(value, "length" if unit == "mm" else "angle")
        except ValueError as exc:
            self.error(path, str(exc))
            return None

    def raise_if_any(self) -> None:
        if self.issues:
            raise SpecError(self.issues)


def _applies(when: str, robot: Robot) -> bool:
    return when == "always" or (when == "redundant") == robot.redundant


def _unique(name: str, taken: set[str]) -> str:
    out, i = name, 2
    while out in taken:
        out, i = f"{name} #{i}", i + 1
    taken.add(out)
    return out


def compile_task(robot: Robot, task: Task | TaskSpec) -> CompiledTask:
    """Build the cvxpy problem of ``task`` for ``robot`` (once). Raises SpecError/CompileError."""
    if isinstance(task, TaskSpec):
        task = Task.from_spec(task)
    spec = task.spec
    res = _Resolver(robot, task)
    n = robot.n
    if spec.command == "joints":
        res.error(("command",), "the command frame must be a Cartesian frame, not joints")
    else:
        res.frame(spec.command, ("command",))
    if not spec.objectives:
        res.error(("objectives",), "a task needs at least one objective, e.g. {frame: joints, weights: L}")
    frames: set[str] = {spec.command}
    names: set[str] = set()
    objectives: list[FrameObjective] = []
    constraints: list[ConstraintTerm] = []
    joint_limits: list[JointLimits] = []

    for i, ospec in enumerate(spec.objectives):
        path: PathKey = ("objectives", i)
        if isinstance(ospec, UprightObjectiveSpec):  # Section VI (ccmc/compiler_section6.py)
            make_objective = section6.upright_objective(res, ospec, path)
            if make_objective is not None and _applies(ospec.when, robot):
                frames.add(ospec.frame)
                objectives.append(make_objective(_unique(ospec.name or "upright", names)))
            continue
        if not res.frame(ospec.frame, (*path, "frame")):
            continue
        size = len(res.dof_names(ospec.frame))
        w = res.weights(ospec, path)
        target = res.target(ospec, path, size)
        if w is None or target is None or not _applies(ospec.when, robot):
            continue
        frames.add(ospec.frame)
        rows = FrameRows(ospec.frame, np.arange(size), target[0], target[1], size)
        name = _unique(ospec.name or ospec.frame, names)
        scale = res.scale(ospec.frame, ospec.scale, (*path, "scale"))
        objectives.append(FrameObjective(name, rows, w, n, scale))

    for i, cspec in enumerate(spec.constraints):
        path = ("constraints", i)
        if isinstance(cspec, UprightSpec | RcmSpec):  # Section VI (ccmc/compiler_section6.py)
            make_constraint = section6.constraint(res, cspec, path)
            if make_constraint is not None and _applies(cspec.when, robot):
                frames.add(cspec.frame)
                constraints.append(make_constraint(_unique(cspec.name or f"{cspec.kind} {cspec.frame}", names)))
            continue
        if isinstance(cspec, JointLimitsSpec):
            if cspec.joints == "all":
                index = np.arange(n)
            else:
                bad = [j for j in cspec.joints if j not in robot.joint_names]
                if bad:
                    hint = did_you_mean(bad[0], robot.joint_names)
                    res.error(
                        (*path, "joints"), f"unknown joint '{bad[0]}'{hint}; joints: {', '.join(robot.joint_names)}"
                    )
                    continue
                index = np.array([robot.joint_names.index(j) for j in cspec.joints], dtype=np.intp)
            if _applies(cspec.when, robot):
                name = _unique(cspec.name or "joint-limits", names)
                jl = JointLimits(name, index, list(robot.joint_names), res.units("joints"), n)
                constraints.append(jl)
                joint_limits.append(jl)
            continue
        if not res.frame(cspec.frame, (*path, "frame")):
            continue
        size = len(res.dof_names(cspec.frame))
        picked = res.dofs(cspec.dofs, cspec.frame, (*path, "dofs"))
        target = res.target(cspec, path, size)
        if picked is None or target is None:
            continue
        dof_index, dof_names = picked
        rows = FrameRows(cspec.frame, dof_index, target[0], target[1], size)
        default = f"{cspec.kind} {cspec.frame}"
        units = [res.units(cspec.frame)[j] for j in dof_index]
        term: ConstraintTerm | None = None
        if isinstance(cspec, IntervalSpec):
            if cspec.bound is not None:
                hi = res.bound(cspec.bound, cspec.frame, dof_index, (*path, "bound"))
                if hi is None:
                    continue
                lo: BoundFn | None = negated(hi)
                up: BoundFn | None = hi
            else:
                lo = up = None
                if cspec.lower is not None:
                    lo = res.bound(cspec.lower, cspec.frame, dof_index, (*path, "lower"))
                if cspec.upper is not None:
                    up = res.bound(cspec.upper, cspec.frame, dof_index, (*path, "upper"))
                if (cspec.lower is not None and lo is None) or (cspec.upper is not None and up is None):
                    continue
            if _applies(cspec.when, robot):
                term = IntervalConstraint(_unique(cspec.name or default, names), rows, dof_names, units, n, lo, up)
        elif isinstance(cspec, NormSpec | PolygonSpec):
            bfn = res.bound(cspec.bound, cspec.frame, dof_index[:1], (*path, "bound"))
            if len(set(units)) > 1:
                res.error((*path, "dofs"), f"a {cspec.kind} bound covers DOF of one kind (all mm or all rad)")
                continue
            if isinstance(cspec, PolygonSpec) and len(dof_index) != 2:
                res.error(
                    (*path, "dofs"),
                    f"a polygon (eq. 4) approximates a 2-D norm: give exactly 2 DOF, got {len(dof_index)}",
                )
                continue
            if bfn is None or not _applies(cspec.when, robot):
                continue
            cname = _unique(cspec.name or default, names)
            if isinstance(cspec, NormSpec):
                term = NormConstraint(cname, rows, n, bfn, units[0])
            else:
                term = PolygonConstraint(cname, rows, n, bfn, cspec.sides, cspec.fit, units[0])
        elif isinstance(cspec, LinearSpec):
            H = np.asarray(cspec.H, dtype=float)
            if H.size and H.shape[1] != len(dof_index):
                res.error((*path, "H"), f"H has {H.shape[1]} columns but {len(dof_index)} DOF are selected")
                continue
            if not H.size:
                res.error((*path, "H"), "H is empty")
                continue
            if _applies(cspec.when, robot):
                term = LinearConstraint(_unique(cspec.name or default, names), rows, n, H, np.asarray(cspec.h))
        if term is not None:
            frames.add(cspec.frame)
            constraints.append(term)

    section6.check_passive(res, constraints)
    if spec.objectives and not objectives and not res.issues:
        kind = "redundant" if robot.redundant else "deficient"
        res.error(
            ("objectives",),
            f"no objective applies to robot '{robot.name}' ({kind}: {robot.n_free} free axes); "
            "give at least one objective `when: always` or `when: " + kind + "`",
        )
    res.raise_if_any()
    if robot.lock:
        index = np.array([robot.joint_names.index(j) for j in robot.lock], dtype=np.intp)
        bands = np.array(list(robot.lock.values()))
        constraints.append(JointLock("lock", index, bands, list(robot.joint_names), res.units("joints"), n))

    dq = cp.Variable(n, name="dq")
    costs = []
    for obj in objectives:
        expr = obj.build(dq)
        _check_dpp(expr, obj.name)
        costs.append(expr)
    cons: list[cp.Constraint] = []
    for con in constraints:
        built = con.build(dq)
        for c in built:
            _check_dpp(c, con.name)
        cons += built
    problem = cp.Problem(cp.Minimize(OBJECTIVE_SCALE * cp.sum(cp.hstack(costs))), cons)
    if not problem.is_dcp(dpp=True):  # type: ignore[call-arg]
        raise CompileError("the compiled problem is not DPP; report this as a ccmc bug")
    cartesian = tuple(f for f in sorted(frames) if f != "joints")
    return CompiledTask(
        robot=robot,
        task=task,
        dq=dq,
        objectives=objectives,
        constraints=constraints,
        problem=problem,
        frames=cartesian,
        command_frame=spec.command,
        joint_limits=joint_limits,
    )


def _check_dpp(obj: Any, name: str) -> None:
    if not obj.is_dcp(dpp=True):
        raise CompileError(f"term '{name}' is not DPP (disciplined parametrized); it cannot be compiled once")


def term_names(compiled: CompiledTask) -> Sequence[str]:
    return [t.name for t in compiled.objectives] + [c.name for c in compiled.constraints]
