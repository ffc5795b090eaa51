"""Staged tasks (Section IV-A-3): a task broken into stages, each with its own weights.

A task file's ``stages`` list runs in order. Each stage may set objective weights and
constraint bounds, a command profile (a fixed per-step ``command`` or a ``goal`` position
approached at ``speed``) and extra ``constraints``; it ends after ``steps`` steps or when
``until`` holds (the command frame within ``distance`` of the stage goal, or an objective's
weighted residual below a value), whichever comes first.

Stages that add no constraints share one compiled problem: entering a stage sets weights
(``Controller.set_weights``) and bounds (:meth:`~ccmc.terms.base.Constraint.apply_bound`), which
take effect at the next step; nothing is rebuilt. A stage with its own constraints has a second
problem, compiled once when the :class:`StagedController` is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.backends import DEFAULT_BACKEND
from ccmc.controller import Controller
from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.resolve import Resolver
from ccmc.result import StepResult
from ccmc.robot import Robot
from ccmc.spec.loader import Source
from ccmc.spec.task import StageSpec, TaskSpec
from ccmc.task_file import Task, load_task
from ccmc.terms.base import Constraint
from ccmc.terms.bound import Bound

PathKey = tuple[str | int, ...]


@dataclass(frozen=True)
class StagedStep:
    """One step of a staged task: the controller's result and where in the task it happened."""

    result: StepResult
    stage: str
    """Name of the stage this step ran in."""
    stage_index: int
    stage_step: int
    """Step number within the stage (from 1)."""
    command: Array
    """The command sent to the controller (command frame, mm and rad)."""
    switched: bool = False
    """True on the first step of a stage after the first."""
    finished: bool = False
    """True when the last stage had ended before this call: nothing was solved, dq is zero."""


@dataclass
class StagedRun:
    """A staged task run from ``q0``: every step, joints after each, and how it ended."""

    q0: Array
    steps: list[StagedStep] = field(default_factory=list)
    q: list[Array] = field(default_factory=list)
    finished: bool = False
    """The last stage ended (rather than max_steps or a step that did not move)."""

    def switches(self) -> list[tuple[int, str]]:
        """(global step index from 0, stage name) of every stage entered after the first."""
        return [(k, s.stage) for k, s in enumerate(self.steps) if s.switched]


@dataclass
class _Stage:
    spec: StageSpec
    controller: Controller
    weights: dict[str, Any]
    bounds: dict[str, Bound]
    command: Array | None
    goal: Array | None
    speed: float
    distance: float | None


class StagedController:
    """Runs a staged task: ``step(q)`` switches stages when due, then solves one step.

    ``task`` is a task file, a :class:`~ccmc.task_file.Task` or a :class:`TaskSpec` with ``stages``.
    Controller options (``backend``, ``raise_errors``, ...) apply to every compiled problem.
    """

    def __init__(
        self, robot: Robot, task: Task | TaskSpec | str | Path, backend: str = DEFAULT_BACKEND, **options: Any
    ) -> None:
        if isinstance(task, str | Path):
            task = load_task(task)
        elif isinstance(task, TaskSpec):
            task = Task.from_spec(task)
        self.robot = robot
        self.task = task
        spec = task.spec
        self._res = Resolver(robot, task.source, spec.command, spec)
        if not spec.stages:
            self._error(("stages",), "the task has no stages; add e.g. stages: [{name: approach, steps: 50}]")
            self._raise_if_any()
        names = [s.name for s in spec.stages]
        for i, name in enumerate(names):
            if names.index(name) != i:
                self._error(("stages", i, "name"), f"stage name '{name}' is used twice")
        for i, s in enumerate(spec.stages[:-1]):
            if s.steps is None and s.until is None:
                message = f"stage '{s.name}' never ends: give steps and/or until (only the last stage may run on)"
                self._error(("stages", i), message)
        self._raise_if_any()
        self.base = Controller(robot, task, backend, **options)
        self.controllers: list[Controller] = [self.base]
        self._stages = [self._resolve(i, s, backend, options) for i, s in enumerate(spec.stages)]
        self._raise_if_any()
        self._defaults = {id(c): self._snapshot(c) for c in self.controllers}
        self.index = 0
        self.stage_step = 0
        self.done = False
        self._last: StepResult | None = None
        self._enter(0)

    # -- resolving the stage specs (once) ---------------------------------------------------
    def _error(self, path: PathKey, message: str) -> None:
        self._res.error(path, message)

    def _raise_if_any(self) -> None:
        self._res.raise_if_any()

    def _stage_controller(self, i: int, stage: StageSpec, backend: str, options: dict[str, Any]) -> Controller:
        spec = self.task.spec
        if not stage.constraints:
            return self.base
        extra = spec.model_copy(update={"constraints": [*spec.constraints, *stage.constraints], "stages": []})
        source = None
        if self.task.source is not None:
            # the extra constraints are reported where they are written: stages[i].constraints[j]
            src = self.task.source
            positions = dict(src.positions)
            start = len(spec.constraints)
            for key, pos in src.positions.items():
                if len(key) >= 4 and key[:3] == ("stages", i, "constraints") and isinstance(key[3], int):
                    positions[("constraints", start + key[3], *key[4:])] = pos
            source = Source(src.file, src.data, positions, parent=src.parent)
        controller = Controller(self.robot, Task(extra, source), backend, **options)
        self.controllers.append(controller)
        return controller

    def _resolve(self, i: int, stage: StageSpec, backend: str, options: dict[str, Any]) -> _Stage:
        path: PathKey = ("stages", i)
        controller = self._stage_controller(i, stage, backend, options)
        objectives = set(controller.objective_names)
        for name in stage.weights:
            if name not in objectives:
                self._error((*path, "weights", name), _unknown("objective", name, objectives))
        bounds: dict[str, Bound] = {}
        terms = {c.name: c for c in controller.compiled.constraints}
        for name, value in stage.bounds.items():
            where = (*path, "bounds", name)
            if name not in terms:
                self._error(where, _unknown("constraint", name, terms))
                continue
            bound = self._bound(terms[name], value, where)
            if bound is not None:
                bounds[name] = bound
        goal = speed = distance = None
        if stage.goal is not None:
            goal = np.asarray(stage.goal.position, dtype=float)
            speed = self._res.number(stage.goal.speed, "mm", (*path, "goal", "speed"))
            if speed is not None and speed <= 0:
                self._error((*path, "goal", "speed"), f"speed must be > 0 mm per step, got {speed:g}")
        if stage.until is not None and stage.until.distance is not None:
            distance = self._res.number(stage.until.distance, "mm", (*path, "until", "distance"))
        if stage.until is not None and stage.until.residual is not None and stage.until.residual not in objectives:
            self._error((*path, "until", "residual"), _unknown("objective", stage.until.residual, objectives))
        command = None if stage.command is None else np.asarray(stage.command, dtype=float)
        if command is None and goal is None and self.task.spec.protocol is not None:
            command = np.asarray(self.task.spec.protocol.command, dtype=float)
        return _Stage(stage, controller, dict(stage.weights), bounds, command, goal, speed or 0.0, distance)

    def _bound(self, term: Constraint, value: Any, path: PathKey) -> Bound | None:
        """The stage's bound for ``term``, in the term's units (the task's bound resolver)."""
        slot = term.bound_slot()
        if slot is None:
            self._error(path, f"constraint '{term.name}' has no bound a stage can set")
            return None
        bound = self._res.bound(value, list(slot.units), path, relative=slot.relative)
        if bound is None:
            return None
        low = float(bound.constant.min())
        if low < 0 or float(bound.factor.min()) < 0 or (slot.strict and low == 0):
            self._error(path, f"bound must be {'> 0' if slot.strict else '>= 0'}, got {low:g}")
            return None
        return bound

    # -- switching ------------------------------------------------------------------------
    @staticmethod
    def _snapshot(controller: Controller) -> tuple[dict[str, Array], dict[str, Any]]:
        weights = {o.name: o.weights.copy() for o in controller.compiled.objectives}
        return weights, {c.name: c.saved_bounds() for c in controller.compiled.constraints}

    def _enter(self, index: int) -> None:
        """Make stage ``index`` current: its controller's weights and bounds set, nothing rebuilt."""
        self.index = index
        self.stage_step = 0
        self._last = None
        stage = self._stages[index]
        controller = stage.controller
        weights, bounds = self._defaults[id(controller)]
        for obj in controller.compiled.objectives:
            obj.set_weights(weights[obj.name])
        for c in controller.compiled.constraints:
            c.restore_bounds(bounds[c.name])
        for name, w in stage.weights.items():
            controller.set_weights(name, w)
        for name, bound in stage.bounds.items():
            controller.compiled.constraint(name).apply_bound(bound)

    def _ended(self, stage: _Stage, q: Array) -> bool:
        spec = stage.spec
        if spec.steps is not None and self.stage_step >= spec.steps:
            return True
        until = spec.until
        if until is None:
            return False
        if until.distance is not None and stage.distance is not None:
            return self.distance_to_goal(q) < stage.distance
        if until.residual is not None and until.below is not None and self._last is not None:
            return self._last.moved and self._last.residuals.get(until.residual, np.inf) < until.below
        return False

    @property
    def stage(self) -> StageSpec:
        """The current stage's spec."""
        return self._stages[self.index].spec

    @property
    def controller(self) -> Controller:
        """The controller (compiled problem) of the current stage."""
        return self._stages[self.index].controller

    def ended(self, q: Any) -> bool:
        """True when the last stage has ended at ``q``: the next :meth:`step` would be a finished one."""
        if self.done:
            return True
        last = self.index == len(self._stages) - 1
        return last and self._ended(self._stages[self.index], self.robot.check_q(q))

    def distance_to_goal(self, q: Array) -> float:
        """Distance (mm) of the command frame's origin from the current stage's goal at ``q``."""
        goal = self._stages[self.index].goal
        if goal is None:
            raise InputError(f"stage '{self.stage.name}' has no goal")
        T = self.robot.fk(q, self.task.spec.command)
        return math.hypot(*(goal - T[:3, 3]).tolist())  # no overflow for a far goal (np.linalg.norm squares)

    def stage_command(self, q: Array) -> Array:
        """The current stage's command at ``q``: its fixed command, or a step towards its goal."""
        stage = self._stages[self.index]
        if stage.goal is not None:
            T = self.robot.fk(q, self.task.spec.command)
            d = stage.goal - T[:3, 3]
            dist = math.hypot(*d.tolist())
            if dist > stage.speed:
                d *= stage.speed / dist
            return np.concatenate((T[:3, :3].T @ d, np.zeros(3)))
        if stage.command is None:
            raise InputError(
                f"stage '{stage.spec.name}' has no command profile (command, goal or the task's protocol); "
                "pass one: step(q, command)"
            )
        return stage.command

    def step(self, q: Any, command: Any = None) -> StagedStep:
        """Switch stages if the current one has ended at ``q``, then one control step.

        ``command`` (command frame, mm and rad) overrides the stage's profile, e.g. from a
        joystick. After the last stage has ended, returns a finished step with zero dq.
        """
        qv = self.robot.check_q(q)
        switched = False
        while not self.done and self._ended(self._stages[self.index], qv):
            if self.index + 1 == len(self._stages):
                self.done = True
            else:
                self._enter(self.index + 1)
                switched = True
        name = self.stage.name
        if self.done:
            zero = np.zeros(self.robot.n)
            result = StepResult(dq=zero, status="ok", message=f"staged task finished (stage '{name}' ended)")
            return StagedStep(result, name, self.index, self.stage_step, np.zeros(6), finished=True)
        cmd = self.stage_command(qv) if command is None else np.asarray(command, dtype=float)
        result = self.controller.step(qv, cmd)
        self.stage_step += 1
        self._last = result
        return StagedStep(result, name, self.index, self.stage_step, cmd, switched=switched and self.index > 0)

    def run(self, q0: Any = None, max_steps: int = 100_000) -> StagedRun:
        """Step from ``q0`` (default: home), integrating ``q += dq``, until the last stage ends.

        Also stops at ``max_steps`` or at a step that does not move (``finished`` is then False).
        """
        q = self.robot.home.copy() if q0 is None else self.robot.check_q(q0).copy()
        run = StagedRun(q0=q.copy())
        for _ in range(max_steps):
            s = self.step(q)
            if s.finished:
                run.finished = True
                break
            run.steps.append(s)
            if not s.result.moved:
                break
            q = q + s.result.dq
            run.q.append(q.copy())
        return run


def _unknown(kind: str, name: str, choices: Any) -> str:
    from ccmc.errors import unknown_name

    return unknown_name(kind, name, sorted(choices))
