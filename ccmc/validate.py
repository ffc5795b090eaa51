"""Validate robot and task files: what ``ccmc validate`` runs, usable from Python.

Three levels of checks, each reported with ``file:line:col``:

1. **The file**: YAML, the pydantic model (keys, types, weight symbols), a robot's chain.
2. **A task without a robot** (:func:`check_task`): everything that does not depend on one —
   the command frame, DOF names, units and bound values, list lengths (weights, scales,
   targets, ``H``), polygon and norm DOF, stage structure and lengths, scene poses, keep-in /
   keep-out parts and regions (a mesh region's file is read and checked as when the task runs,
   by ccmc's own reader, once per task; coal, which only a controller's queries need, is not
   imported). Every entry on a Cartesian frame goes through the same builder as when the task
   is compiled, against a stand-in robot that has every frame (:class:`AnyRobot`); entries in
   joint space (``frame: joints``, ``joint-limits``) and term kinds registered from outside
   ccmc need a robot.
3. **A task on a robot** (:func:`check_on_robot`): frame and joint names, joint-space sizes and
   units, ``when``, passive joints, stage weights and bounds by name: every check of
   :func:`ccmc.compiler.compile_task` before it builds the cvxpy problem (which only a ccmc bug
   can make fail), without importing cvxpy.

:func:`validate_paths` runs them over files and folders. The robots a task is checked on are
the ``robots`` given (each task must pass on each: the task is meant for them), else the
robot files among the paths (each task must pass on at least one of them: a task meant for
the 8-axis PLRCM need not compile on a robot with passive joints); with neither, the report
says that level 3 was not done.

A sweep file (top-level ``tasks``, ``robots`` or ``axes``) is checked as ``ccmc sweep`` checks
it before a run (:func:`ccmc.sweep.plan.plan_sweep`): the file, then its names against its own
robots and tasks, every task variant compiled (this imports cvxpy).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ccmc.errors import CcmcError, SpecError, SpecIssue

if TYPE_CHECKING:
    from ccmc.resolve import Resolver
    from ccmc.robot import Robot
    from ccmc.spec.loader import Source
    from ccmc.task_file import Task

ROBOT_KEYS = {"chain", "joints", "extend", "lock"}
TASK_KEYS = {"command", "objectives", "constraints", "protocol"}
SWEEP_KEYS = {"tasks", "robots", "axes"}
PathKey = tuple[str | int, ...]


@dataclass(frozen=True)
class FileResult:
    """One path given to :func:`validate_paths`: what it is and what was found in it."""

    path: str
    kind: str
    """'robot', 'task', 'sweep', or '' when it could not be read or is none of them."""
    issues: tuple[SpecIssue, ...] = ()
    readable: bool = True
    robots_ok: tuple[str, ...] = ()
    """A task: the robots it was checked on and passed."""
    robots_failed: tuple[str, ...] = ()
    """A task: the robots it was checked on and failed (errors only when it is meant for them)."""

    @property
    def ok(self) -> bool:
        return self.readable and not self.issues


@dataclass
class ValidationReport:
    """Every path checked, every issue found (empty when all are valid), and what was not checked."""

    files: list[FileResult] = field(default_factory=list)
    robots: list[str] = field(default_factory=list)
    """Names of the robots the tasks were checked on."""
    every_robot: bool = False
    """True: each task must pass on every robot (``--robot``); False: on at least one."""
    every_pair: bool = False
    """True: each task was checked on every robot (else, in the at-least-one rule, until one passed)."""
    robot_issues: list[SpecIssue] = field(default_factory=list)
    """Problems of the ``robots`` given (a missing or invalid ``--robot`` file)."""
    notes: list[SpecIssue] = field(default_factory=list)
    """Not errors: a task that fails on some of the robot files given but passes on another."""

    @property
    def checked(self) -> list[str]:
        """Paths read and checked (a missing or unreadable path is not)."""
        return [f.path for f in self.files if f.readable]

    @property
    def unreadable(self) -> list[str]:
        return [f.path for f in self.files if not f.readable]

    @property
    def issues(self) -> list[SpecIssue]:
        """Every error: the ``robots``' problems first, then each file's, in order."""
        return [*self.robot_issues, *(i for f in self.files for i in f.issues)]

    @property
    def ok(self) -> bool:
        return not self.issues

    @property
    def tasks(self) -> list[FileResult]:
        return [f for f in self.files if f.kind == "task"]

    @property
    def robot_files(self) -> list[FileResult]:
        return [f for f in self.files if f.kind == "robot"]

    @property
    def tasks_on_robots(self) -> bool:
        """Whether the tasks were checked on a robot (level 3 of the module doc)."""
        return bool(self.robots)


def expand_paths(paths: Iterable[str | Path]) -> list[Path]:
    """Files as given; directories expand to the ``*.yaml`` / ``*.yml`` files under them."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(f for f in p.rglob("*") if f.suffix in (".yaml", ".yml") and f.is_file())
        else:
            out.append(p)
    return out


def kind_of_source(source: Source) -> str:
    """'robot', 'task' or 'sweep', from the file's top-level keys; SpecError if none."""
    keys = set(source.data) if isinstance(source.data, dict) else set()
    if keys & SWEEP_KEYS:  # (a sweep may have a command too)
        return "sweep"
    if keys & ROBOT_KEYS:
        return "robot"
    if keys & TASK_KEYS:
        return "task"
    raise SpecError(
        [SpecIssue(source.file, 1, 1, "", "neither a robot file (chain/joints or extend) nor a task file (command)")]
    )


def file_kind(path: Path) -> str:
    """'robot', 'task' or 'sweep', from the file's top-level keys; SpecError if none."""
    from ccmc.spec.loader import load_source

    return kind_of_source(load_source(path))


# -- level 2: a task without a robot ------------------------------------------------------------


class _EveryName(tuple[str, ...]):
    """The frames of :class:`AnyRobot`: every name is one (nothing is listed)."""

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name != "joints"


class _EveryPart(Mapping[str, Any]):
    """The parts of :class:`AnyRobot`: every name but the task's own parts is one (a part of
    the robot's ``geometry:``, checked on a robot; nothing is listed)."""

    def __init__(self, task_parts: Iterable[str] = ()) -> None:
        self._task_parts = frozenset(task_parts)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name not in self._task_parts

    def __getitem__(self, name: str) -> Any:
        if name not in self:
            raise KeyError(name)
        from ccmc.envelope.parts import Part

        return Part(name, "any", ((0.0, 0.0, 0.0),), 0.0)

    def __iter__(self) -> Iterator[str]:
        return iter(())

    def __len__(self) -> int:
        return 0


class AnyRobot:
    """A stand-in robot for the checks that need none: it has every Cartesian frame, every part
    the task does not declare itself, and no joints.

    A builder given an entry on a Cartesian frame reads nothing else of the robot but its
    name, ``n`` (for the term it would make, which is never made here) and its parts.
    """

    name = "any robot"
    frames = _EveryName()
    joint_names: tuple[str, ...] = ()
    n = 0

    def __init__(self, task_parts: Iterable[str] = ()) -> None:
        self.parts = _EveryPart(task_parts)


_ROBOT_FREE_KINDS: tuple[type, ...] = ()


def _robot_free_kinds() -> tuple[type, ...]:
    """The shipped spec kinds whose Cartesian entries a builder checks without a robot."""
    global _ROBOT_FREE_KINDS
    if not _ROBOT_FREE_KINDS:
        from ccmc.spec import envelope
        from ccmc.spec import task as t

        _ROBOT_FREE_KINDS = (
            t.ObjectiveSpec,
            t.IntervalSpec,
            t.NormSpec,
            t.PolygonSpec,
            t.LinearSpec,
            t.UprightObjectiveSpec,
            t.UprightSpec,
            t.RcmSpec,
            t.RcmObjectiveSpec,
            envelope.KeepInSpec,
            envelope.KeepOutSpec,
        )
    return _ROBOT_FREE_KINDS


def check_task(task: Task, loaded: dict[str, Any] | None = None) -> list[SpecIssue]:
    """Every problem of ``task`` that is one on any robot (level 2 of the module doc).

    ``loaded``: a dict that receives the files the task's entries read (its mesh regions), for
    :func:`check_on_robot` to reuse rather than read them again."""
    from ccmc import terms as _terms  # noqa: F401  (registers the shipped kinds' builders)
    from ccmc.resolve import Resolver
    from ccmc.spec.task import JointLimitsSpec, RcmObjectiveSpec, RcmSpec
    from ccmc.terms.registry import BUILDERS

    spec = task.spec
    res = Resolver(AnyRobot(spec.geometry), task.source, spec.command, spec)  # type: ignore[arg-type]
    res.scene()  # the scene frames' poses (units), named by an entry or not
    if spec.command == "joints":
        res.error(("command",), "the command frame must be a Cartesian frame, not joints")
    if not spec.objectives:
        res.error(("objectives",), "a task needs at least one objective, e.g. {frame: joints, weights: L}")
    free = _robot_free_kinds()
    for section in ("objectives", "constraints"):
        for i, entry in enumerate(getattr(spec, section)):
            path: PathKey = (section, i)
            builder = BUILDERS.get(type(entry))
            if builder is None or type(entry) not in free or isinstance(entry, JointLimitsSpec):
                continue  # a kind from outside ccmc, or joint-limits: checked on a robot
            if getattr(entry, "frame", None) == "joints" and type(entry).__name__ not in _JOINT_SPACE_REFUSED:
                _joint_space_target(res, entry, path)
                continue
            if isinstance(entry, RcmSpec | RcmObjectiveSpec) and isinstance(entry.port, str):
                entry = entry.model_copy(update={"port": [0.0, 0.0, 0.0]})  # a port frame: checked on a robot
            try:
                builder(res, entry, path)
            except AttributeError:  # the builder needs more of a robot than a name: checked on one
                continue
    _check_stages(res, spec)
    if loaded is not None:
        loaded.update(_files_read(res))
    return res.issues


def _files_read(res: Resolver) -> dict[str, Any]:
    """The files a resolver read without error (mesh regions), keyed as :attr:`Resolver.shared` keys them."""
    return {key: made for key, made in res.shared.items() if key.startswith("mesh:") and made is not None}


_JOINT_SPACE_REFUSED = ("UprightObjectiveSpec", "UprightSpec", "RcmSpec", "RcmObjectiveSpec")
"""Kinds whose builder refuses ``frame: joints`` by itself (a Cartesian kind)."""


def _joint_space_target(res: Resolver, entry: Any, path: PathKey) -> None:
    """A joint-space entry's target: 'command' and 'carried' are refused on any robot."""
    if isinstance(getattr(entry, "target", None), str):
        res.target(entry, path, 0)


def _check_stages(res: Resolver, spec: Any) -> None:
    """The stages' structure and the numbers that need no robot (a stage's names: on a robot)."""
    names = [s.name for s in spec.stages]
    for i, stage in enumerate(spec.stages):
        path: PathKey = ("stages", i)
        if names.index(stage.name) != i:
            res.error((*path, "name"), f"stage name '{stage.name}' is used twice")
        if i < len(spec.stages) - 1 and stage.steps is None and stage.until is None:
            res.error(
                path, f"stage '{stage.name}' never ends: give steps and/or until (only the last stage may run on)"
            )
        if stage.goal is not None:
            speed = res.number(stage.goal.speed, "mm", (*path, "goal", "speed"))
            if speed is not None and speed <= 0:
                res.error((*path, "goal", "speed"), f"speed must be > 0 mm per step, got {speed:g}")
        if stage.until is not None and stage.until.distance is not None:
            res.number(stage.until.distance, "mm", (*path, "until", "distance"))


# -- level 3: a task on a robot -----------------------------------------------------------------


def check_on_robot(robot: Robot, task: Task, loaded: dict[str, Any] | None = None) -> list[SpecIssue]:
    """Every problem of ``task`` on ``robot``: the checks of ``compile_task`` before the cvxpy
    problem is built (frames, DOF, units, weights, bounds, ``when``, task checks), and the names a
    stage's weights and bounds refer to. Imports no solver. ``loaded``: files already read
    without error by :func:`check_task` (its mesh regions)."""
    from ccmc.resolve import Resolver
    from ccmc.task_terms import build_terms

    spec = task.spec
    res = Resolver(robot, task.source, spec.command, spec)
    res.shared.update(loaded or {})
    res.scene()
    objectives, constraints = build_terms(res, spec, robot, make_all=True)
    if spec.stages and not res.issues:
        _check_stage_names(res, spec, objectives, constraints)
    return res.issues


def _check_stage_names(res: Resolver, spec: Any, objectives: Sequence[Any], constraints: Sequence[Any]) -> None:
    """A stage's weights, bounds and residual name objectives and constraints of the task
    (a stage's own constraints included); its bounds have the units of their constraint."""
    from ccmc.errors import unknown_name

    obj_names = {o.name for o in objectives}
    con = {c.name: c for c in constraints}
    for i, stage in enumerate(spec.stages):
        path: PathKey = ("stages", i)
        for name in stage.weights:
            if name not in obj_names:
                res.error((*path, "weights", name), unknown_name("objective", name, sorted(obj_names)))
        if stage.constraints:
            continue  # its bounds may name its own constraints: checked when the stage is compiled
        for name, value in stage.bounds.items():
            where = (*path, "bounds", name)
            if name not in con:
                res.error(where, unknown_name("constraint", name, sorted(con)))
                continue
            slot = con[name].bound_slot()
            if slot is None:
                res.error(where, f"constraint '{name}' has no bound a stage can set")
                continue
            res.bound(value, list(slot.units), where, relative=slot.relative)
        residual = stage.until.residual if stage.until is not None else None
        if residual is not None and residual not in obj_names:
            res.error((*path, "until", "residual"), unknown_name("objective", residual, sorted(obj_names)))


# -- files ----------------------------------------------------------------------------------------


def _issues_of(exc: SpecError | CcmcError, path: str) -> tuple[SpecIssue, ...]:
    if isinstance(exc, SpecError):
        return exc.issues or (SpecIssue(path, 0, 0, "", "invalid file"),)
    return (SpecIssue(path, 0, 0, "", str(exc)),)


def _on_robot(issue: SpecIssue, robot: str) -> SpecIssue:
    """``issue`` saying which robot it is on (unless its message names it already)."""
    if f"robot '{robot}'" in issue.message:
        return issue
    return SpecIssue(issue.file, issue.line, issue.column, issue.field, f"{issue.message} (on robot '{robot}')")


def validate_paths(
    paths: Iterable[str | Path],
    robot: str | Path | Sequence[str | Path] | None = None,
    *,
    every_pair: bool = False,
) -> ValidationReport:
    """Check every file (folders: their ``*.yaml`` / ``*.yml``) and every task on robots.

    ``robot``: one or more robot files every task must pass on (an empty list: robots were
    named but none can be used, so no task is checked on one). Without it (None), the robot
    files among ``paths`` are used, and each task must pass on at least one of them: it is
    checked on them in order until one passes, or on every one with ``every_pair`` (then the
    report's ``notes`` say where it does not compile). A missing,
    special (FIFO, device) or invalid file is an error of its own, never opened for reading
    when it cannot be read safely (the loader refuses it).
    """
    from ccmc.robot_file import load_robot
    from ccmc.spec.loader import load_source, validate
    from ccmc.spec.task import TaskSpec
    from ccmc.task_file import Task

    report = ValidationReport()
    given: list[str | Path] = [] if robot is None else [robot] if isinstance(robot, str | Path) else list(robot)
    declared: list[tuple[str, Robot]] = []
    for r in given:
        try:
            loaded = load_robot(r)
        except CcmcError as exc:
            report.robot_issues += _issues_of(exc, str(r))
        else:
            declared.append((loaded.name, loaded))
    robots_in_paths: list[tuple[str, Robot]] = []
    tasks: list[tuple[int, Task, dict[str, Any]]] = []
    for p in expand_paths(paths):
        path = str(p)
        try:
            source = load_source(p)
        except SpecError as exc:
            readable = not exc.issues or exc.issues[0].line != 0  # line 0: the file itself cannot be read
            report.files.append(FileResult(path, "", _issues_of(exc, path), readable=readable))
            continue
        kind = ""
        try:
            kind = kind_of_source(source)
            if kind == "robot":
                loaded = load_robot(p)
                robots_in_paths.append((loaded.name, loaded))
                report.files.append(FileResult(path, "robot"))
            elif kind == "sweep":
                from ccmc.sweep.plan import plan_sweep

                plan_sweep(p)  # its names against its own robots and tasks, every variant compiled
                report.files.append(FileResult(path, "sweep"))
            else:
                task = Task(spec=validate(TaskSpec, source), source=source)  # load_task(p), read once
                files_read: dict[str, Any] = {}
                problems = check_task(task, files_read)
                report.files.append(FileResult(path, "task", tuple(problems)))
                if not problems:
                    tasks.append((len(report.files) - 1, task, files_read))
        except CcmcError as exc:
            report.files.append(FileResult(path, kind, _issues_of(exc, path)))
    every = robot is not None  # robots were named (possibly none valid): a task must pass on each
    robots = declared if every else robots_in_paths
    report.robots = [name for name, _ in robots]
    report.every_robot = every
    report.every_pair = every or every_pair
    if robots:
        for index, task, files_read in tasks:
            report.files[index] = _on_robots(
                report, report.files[index], task, robots, files_read, every=every, until_one=not (every or every_pair)
            )
    return report


def _on_robots(
    report: ValidationReport,
    result: FileResult,
    task: Task,
    robots: list[tuple[str, Robot]],
    loaded: dict[str, Any],
    *,
    every: bool,
    until_one: bool,
) -> FileResult:
    """``result`` with the task checked on the robots (``until_one``: until one passes): errors
    per the rule of :func:`validate_paths`."""
    found: list[tuple[str, list[SpecIssue]]] = []
    for name, r in robots:
        try:
            issues = check_on_robot(r, task, loaded)
        except CcmcError as exc:
            issues = list(_issues_of(exc, result.path))
        found.append((name, issues))
        if until_one and not issues:
            break
    passed = tuple(name for name, issues in found if not issues)
    failed = [(name, issues) for name, issues in found if issues]
    names = tuple(name for name, _ in failed)

    def named(issue: SpecIssue, name: str) -> SpecIssue:  # which robot: only when there are several
        return _on_robot(issue, name) if len(robots) > 1 else issue

    if every:
        errors = tuple(named(i, name) for name, issues in failed for i in issues)
        return FileResult(result.path, "task", errors, robots_ok=passed, robots_failed=names)
    if passed:
        for name, issues in failed:
            first = issues[0]
            more = f" (and {len(issues) - 1} more)" if len(issues) > 1 else ""
            note = f"does not compile on robot '{name}': {first.field + ': ' if first.field else ''}{first.message}"
            report.notes.append(SpecIssue(result.path, first.line, first.column, "", note + more))
        return FileResult(result.path, "task", (), robots_ok=passed, robots_failed=names)
    name, issues = min(failed, key=lambda f: len(f[1]))  # the closest robot: the fewest problems
    closing = SpecIssue(
        result.path,
        0,
        0,
        "",
        f"does not compile on any of the {len(failed)} robot files given ({', '.join(names)}); "
        f"above: its problems on robot '{name}' (the fewest)"
        if len(failed) > 1
        else f"does not compile on robot '{name}', the only robot file given",
    )
    errors = (*(named(i, name) for i in issues), closing)
    return FileResult(result.path, "task", errors, robots_ok=(), robots_failed=names)


def issue_dict(issue: SpecIssue) -> dict[str, Any]:
    """A :class:`SpecIssue` as JSON data (line and column 0: the file as a whole)."""
    return {
        "file": issue.file,
        "line": issue.line,
        "column": issue.column,
        "field": issue.field,
        "message": issue.message,
    }


def report_dict(report: ValidationReport) -> dict[str, Any]:
    """The report as JSON data (``ccmc validate --format json``): files, robots, errors, notes."""
    rule = None if not report.robots else "every" if report.every_robot else "any"
    return {
        "ok": report.ok,
        "errors": len(report.issues),
        "checked": len(report.checked),
        "unreadable": len(report.unreadable),
        "robots": report.robots,
        "rule": rule,
        "tasks_on_robots": report.tasks_on_robots,
        "robot_issues": [issue_dict(i) for i in report.robot_issues],
        "files": [
            {
                "path": f.path,
                "kind": f.kind or None,
                "readable": f.readable,
                "ok": f.ok,
                "issues": [issue_dict(i) for i in f.issues],
                **(
                    {"robots_passed": list(f.robots_ok), "robots_failed": list(f.robots_failed)}
                    if f.kind == "task"
                    else {}
                ),
            }
            for f in report.files
        ],
        "notes": [issue_dict(i) for i in report.notes],
    }
