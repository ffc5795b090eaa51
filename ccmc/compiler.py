"""Compile a task with a robot into its terms and one parametrized cvxpy problem (eq. 18-20), once.

Every entry of the task is resolved against the robot by the builder its spec kind registered
(:mod:`ccmc.terms.registry`; frames and DOF names checked, weights to numbers (eq. 21), targets
and bounds, ``when`` against the robot's redundancy), and becomes a term. The cvxpy problem is
generated from the terms' blocks alone, with one set of Parameters per term: the objective
``sum_squares(M dq + r)``, the rows ``G dq <= h``, the cones ``||J dq - t|| <= eps``. Their
values are the rows of the step's stacked problem (:meth:`CompiledTask.set_parameters`): the
problem is built when the task or robot changes (the paper's RC_RECOMPUTE), its Parameters are
set every step it is solved (RC_UPDATE).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from ccmc import terms as _terms  # noqa: F401  (registers the shipped kinds' builders)
from ccmc.errors import CompileError, InputError, unknown_name
from ccmc.resolve import Resolver
from ccmc.revision import Revision
from ccmc.robot import Robot
from ccmc.spec.task import TaskSpec
from ccmc.task_file import Task
from ccmc.task_terms import build_terms
from ccmc.terms.base import Constraint, Objective, Term
from ccmc.terms.joint_limits import JointLock
from ccmc.terms.rows import Block, FrameRows

PathKey = tuple[str | int, ...]

OBJECTIVE_SCALE = 1e6
"""The cvxpy objective is ``OBJECTIVE_SCALE * sum of squared weighted residuals``. Scaling
the objective does not change the minimizer, but costs of Table I's size (weights ~ pi/180 and
0.1 pi/180: ~1e-6 per step, and far less with tuned-down weights) are then well above the
solvers' regularization (Clarabel's static 1e-8) and absolute tolerances, so interior-point
answers agree with an exact active-set solve to ~1e-8 at default tolerances instead of
drifting by up to millimetres in nearly free joint directions."""


@dataclass
class TermProblem:
    """A term's part of the cvxpy problem: its Parameters (``B`` None when the rows are constant)."""

    term: Term
    stack: str
    B: cp.Parameter | None
    V: cp.Parameter
    eps: cp.Parameter | None
    rows: Any
    """``B`` as built into the problem: the Parameter, or the constant rows."""


@dataclass
class CompiledTask:
    """A task compiled for one robot: the terms, the variable dq and the cvxpy problem."""

    robot: Robot
    task: Task
    dq: cp.Variable
    objectives: list[Objective]
    constraints: list[Constraint]
    problem: cp.Problem
    parts: list[TermProblem]
    frames: tuple[str, ...]
    command_frame: str
    scene: dict[str, Any] = field(default_factory=dict)
    """The task's scene frames (:class:`~ccmc.envelope.scene.SceneFrame`) by name."""
    revision: Revision = field(default_factory=Revision)
    """Counts changes of the terms' weights and bounds (each term bumps it when one is assigned)."""
    _elastic: Any = None

    def __post_init__(self) -> None:
        for term in self.terms:
            term.revision = self.revision
            term.seal()
        self._slices: tuple[int, list[Any]] | None = None

    @property
    def terms(self) -> list[Term]:
        """Objectives, then constraints: the order of the stacked problem's layout."""
        return [*self.objectives, *self.constraints]

    def objective(self, name: str) -> Objective:
        for term in self.objectives:
            if term.name == name:
                return term
        raise InputError(unknown_name("objective", name, [t.name for t in self.objectives]))

    def constraint(self, name: str) -> Constraint:
        """The constraint term ``name`` (e.g. to move an rcm port: ``.set_port([x, y, z])``)."""
        for con in self.constraints:
            if con.name == name:
                return con
        raise InputError(unknown_name("constraint", name, [c.name for c in self.constraints]))

    def cone_terms(self) -> list[str]:
        """Names of the constraints whose rows are a second-order cone."""
        return [p.term.name for p in self.parts if p.stack == "cone"]

    def set_parameters(self, problem: Any) -> None:
        """Every Parameter from the loaded stacked problem's rows (:class:`~ccmc.problem.StepProblem`)."""
        if self._slices is None or self._slices[0] != id(problem):
            self._slices = (id(problem), [problem.rows_of(p.term) for p in self.parts])
        B, V = problem.B, problem.V
        for part, rows in zip(self.parts, self._slices[1], strict=True):
            # save_value: the .value setter's checks cost ~80 us a call; shapes are fixed at build
            if part.B is not None:
                part.B.save_value(B[rows.b])
            part.V.save_value(V[rows.v])
            if part.eps is not None:
                part.eps.save_value(V[rows.eps])

    def elastic(self) -> Any:
        """The elastic copy of the hard constraints (:class:`~ccmc.diagnose.ElasticProblem`),
        built on the first infeasible step, once."""
        if self._elastic is None:
            from ccmc.diagnose import ElasticProblem

            self._elastic = ElasticProblem(self)
        return self._elastic


def compile_task(robot: Robot, task: Task | TaskSpec) -> CompiledTask:
    """Build the terms and the cvxpy problem of ``task`` for ``robot`` (once).

    Raises :class:`~ccmc.errors.SpecError` (every problem, located) or :class:`CompileError`.
    """
    if isinstance(task, TaskSpec):
        task = Task.from_spec(task)
    spec = task.spec
    res = Resolver(robot, task.source, spec.command, spec)
    objectives, constraints = build_terms(res, spec, robot)
    scene = res.scene()  # every scene frame's pose checked, named by an entry or not
    res.raise_if_any()
    for term in [*objectives, *constraints]:
        term.rows.prepare()  # what the steps query (a mesh's hierarchy): now, not in the first step
    n = robot.n
    if robot.lock:
        index = np.array([robot.joint_names.index(j) for j in robot.lock], dtype=np.intp)
        bands = np.array(list(robot.lock.values()))
        constraints.append(JointLock("lock", index, bands, list(robot.joint_names), res.units("joints"), n))
    dq = cp.Variable(n, name="dq")
    costs: list[cp.Expression] = []
    cons: list[cp.Constraint] = []
    parts: list[TermProblem] = []
    for term in [*objectives, *constraints]:
        part, expr = _term_problem(term, term.block(robot.limits), dq, n)
        _check_dpp(expr, term.name)
        parts.append(part)
        if part.stack == "objective":
            costs.append(expr)
        else:
            cons.append(expr)
    problem = cp.Problem(cp.Minimize(OBJECTIVE_SCALE * cp.sum(cp.hstack(costs))), cons)
    if not problem.is_dcp(dpp=True):  # type: ignore[call-arg]
        raise CompileError("the compiled problem is not DPP; report this as a ccmc bug")
    frames = {spec.command, *(t.rows.frame for t in [*objectives, *constraints])}
    return CompiledTask(
        robot=robot,
        task=task,
        dq=dq,
        objectives=objectives,
        constraints=constraints,
        problem=problem,
        parts=parts,
        frames=tuple(f for f in sorted(frames) if f != "joints"),
        command_frame=spec.command,
        scene=scene,
    )


def constant_rows(blk: Block, n: int) -> Any:
    """A box block's rows ``C E`` (E selects the joints): constant, or None for rows that change."""
    src = blk.source
    if not blk.box or not isinstance(src, FrameRows):
        return None
    E = np.zeros((src.size, n))
    E[np.arange(src.size), src.dofs] = 1.0
    return np.asarray(blk.C) @ E


def _term_problem(term: Term, blk: Block, dq: cp.Variable, n: int) -> tuple[TermProblem, Any]:
    """The term's Parameters and its cost or constraint, from its block."""
    safe = "".join(c if c.isalnum() else "_" for c in term.name)
    count = blk.count
    constant = constant_rows(blk, n)
    B = None if constant is not None else cp.Parameter((count, n), name=f"{safe}_B")
    rows = constant if constant is not None else B
    V = cp.Parameter(count, name=f"{safe}_V")
    if blk.stack == "objective":
        return TermProblem(term, "objective", B, V, None, rows), cp.sum_squares(rows @ dq + V)
    if blk.stack == "cone":
        eps = cp.Parameter(name=f"{safe}_eps")
        return TermProblem(term, "cone", B, V, eps, rows), cp.norm(rows @ dq - V, 2) <= eps
    return TermProblem(term, "inequality", B, V, None, rows), rows @ dq <= V


def _check_dpp(obj: Any, name: str) -> None:
    if not obj.is_dcp(dpp=True):
        raise CompileError(f"term '{name}' is not DPP (disciplined parametrized); it cannot be compiled once")


def term_names(compiled: CompiledTask) -> Sequence[str]:
    return [t.name for t in compiled.objectives] + [c.name for c in compiled.constraints]
