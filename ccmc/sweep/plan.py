"""A sweep file resolved into a plan: its files, its axes' values, and every run by its index.

The runs are the combinations of the grid dimensions, in this order (the first varies
slowest): task, robot, backend, the ``bound`` and ``margin`` axes, mode, the other grid axes;
each combination is run ``samples`` times with the random axes drawn per sample. So run
``index`` is ``grid_index * samples + sample``, and the runs that share a compiled problem
(a task variant on a robot with a backend) are one contiguous range of indices: a batch is
cut from one such range and a worker compiles it once.

:meth:`Plan.run` makes any run from its index alone (the workers do the same), and
:meth:`RunSpec.key` is a SHA-256 of everything the run's result depends on (the bytes of its
robot and task files, its parameters, the ccmc version): finished runs are found by it on
``--resume``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.errors import CcmcError, SpecError, SpecIssue, did_you_mean
from ccmc.limits import MAX_STEPS, MAX_SWEEP_RUNS, MAX_VALUE
from ccmc.spec.loader import Source, load_source, validate
from ccmc.spec.sweep import AxisSpec, SegmentSpec, SweepSpec
from ccmc.spec.task import Relative, TaskSpec
from ccmc.sweep.axes import AxisValueError, Draw, grid_values, number, random_draw, sample_rng
from ccmc.sweep.files import RobotFile, TaskFile
from ccmc.task_file import Task

DOFS = ("x", "y", "z", "rx", "ry", "rz")
DOF_UNITS = ("mm", "mm", "mm", "rad", "rad", "rad")
VARIANT_TARGETS = ("bound", "margin")
"""Axes that may change the compiled problem: each of their values is a task variant, compiled
once. A ``margin`` axis of a keep-in or keep-out constraint (an envelope) does not: it is set per
run (``Controller.set_envelope``), like a weight, and may be random."""

PathKey = tuple[str | int, ...]

RESERVED_COLUMNS = frozenset(
    {"index", "key", "sample", "task", "robot", "backend", "mode", "q0", "steps", "ok_fraction", "shortfall", "error"}
)
RESERVED_PREFIXES = ("steps_", "first_bad_", "track_", "margin.", "nonlinear.", "residual.", "solve_time",
                     "step_time", "run_time", "error_")  # fmt: skip
"""Result columns: an axis may not take their names."""


def load_sweep(path: str | Path) -> tuple[SweepSpec, Source]:
    """Read and validate a sweep file (``SpecError`` with file:line:col)."""
    source = load_source(path)
    return validate(SweepSpec, source), source


# -- what a run is --------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """Every input of one run, made from its index by :meth:`Plan.run`."""

    index: int
    sample: int
    task: int
    robot: int
    backend: str
    mode: str
    variant: tuple[tuple[str, str, Any], ...]
    """(kind, constraint, value) of every ``bound`` / ``margin`` axis: the compiled task variant."""
    start: tuple[tuple[str, float], ...]
    pose: tuple[tuple[str, tuple[float, ...]], ...]
    """(frame, offset x..rz from its pose at the start joints) of every frame with a pose axis."""
    segments: tuple[tuple[int, tuple[float, ...]], ...]
    """The command profile: (steps, per-step command) in order."""
    weights: tuple[tuple[str, Any], ...]
    limits: tuple[tuple[str, str, float], ...]
    envelopes: tuple[tuple[str, float], ...]
    """(constraint, margin in mm) of every envelope ``margin`` axis: set on the controller per run."""
    values: tuple[tuple[str, Any], ...]
    """Each axis's column and value, as the results show them."""

    @property
    def steps(self) -> int:
        return sum(n for n, _ in self.segments)

    def profile(self) -> np.ndarray:
        """(steps, 6) per-step commands."""
        return np.concatenate([np.tile(np.array(c, dtype=float), (n, 1)) for n, c in self.segments])

    def compile_key(self) -> tuple[Any, ...]:
        """What the compiled problem of this run depends on (runs with one key share a controller)."""
        return (self.task, self.robot, self.backend, _canonical(self.variant))

    def identity(self, plan: Plan) -> dict[str, Any]:
        from ccmc import __version__

        found: dict[str, Any] = {"envelopes": self.envelopes} if self.envelopes else {}
        return found | {
            "ccmc": __version__,
            "robot": plan.robots[self.robot].sha256,
            "task": plan.tasks[self.task].sha256,
            "backend": self.backend,
            "mode": self.mode,
            "variant": self.variant,
            "start": self.start,
            "pose": self.pose,
            "segments": self.segments,
            "weights": self.weights,
            "limits": self.limits,
        }

    def key(self, plan: Plan) -> str:
        """SHA-256 (hex, first 32 digits) of the run's inputs: the same inputs, the same key."""
        return hashlib.sha256(_canonical(self.identity(plan)).encode()).hexdigest()[:32]


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


# -- resolved axes --------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """A resolved axis: its values (a grid) or its draw (random), in ccmc units."""

    index: int
    """Its place in the sweep file's ``axes``."""
    column: str
    target: str
    what: Any
    """joint | (frame, dof) | dof or 'all' | objective | constraint | (joint, side)."""
    grid: tuple[Any, ...] | None = None
    draw: Draw | None = None
    numeric: bool = True
    """Every value is one number (a float column); otherwise the column holds text (JSON)."""
    variant: bool = False
    """Its values change the task file (a ``bound``, an rcm ``margin``): a task variant each."""


@dataclass(frozen=True)
class Dimension:
    """One grid dimension: its name and its values."""

    name: str
    values: tuple[Any, ...]
    axis: Axis | None = None


class _Unit:
    """A value converter with the unit of ranges (``unit``): a callable ``(value, path) -> value``."""

    def __init__(self, unit: str, fn: Any) -> None:
        self.unit = unit
        self.fn = fn

    def __call__(self, value: Any, path: PathKey) -> Any:
        return self.fn(value, path)


def _scalar(unit: str) -> _Unit:
    def convert(value: Any, path: PathKey) -> float:
        if isinstance(value, list | Relative):
            raise AxisValueError(
                f"expected a number (mm or rad, or text with a unit), got {type(value).__name__}", path
            )
        x = number(value, unit, path)
        if abs(x) > MAX_VALUE:
            raise AxisValueError(f"{x:g} is beyond ±{MAX_VALUE:g} (ccmc.limits.MAX_VALUE) of joints and commands", path)
        return x

    return _Unit(unit, convert)


def _vector(value: Any, path: PathKey) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != 6 or not all(isinstance(v, float | int | str) for v in value):
        raise AxisValueError("a command is 6 numbers x, y, z, rx, ry, rz (mm, rad)", path)
    return tuple(number(v, u, (*path, i)) for i, (v, u) in enumerate(zip(value, DOF_UNITS, strict=True)))


def _segments(value: Any, path: PathKey) -> tuple[tuple[int, tuple[float, ...]], ...]:
    """A command value: a 6-vector (one segment of the sweep's steps: steps 0 here) or a sequence."""
    if isinstance(value, list) and value and all(isinstance(s, SegmentSpec) for s in value):
        out = tuple((s.steps, _vector(s.command, (*path, i, "command"))) for i, s in enumerate(value))
        if sum(n for n, _ in out) > MAX_STEPS:
            raise AxisValueError(f"a sequence has at most {MAX_STEPS} steps (ccmc.limits.MAX_STEPS)", path)
        return out
    return ((0, _vector(value, path)),)


# -- the plan ----------------------------------------------------------------------------


@dataclass
class Plan:
    """A validated sweep: files, dimensions, axes; :meth:`run` makes run ``index``."""

    spec: SweepSpec
    name: str
    sweep_file: str
    robots: list[RobotFile]
    tasks: list[TaskFile]
    robot_names: list[str]
    task_names: list[str]
    joint_names: list[tuple[str, ...]]
    dims: list[Dimension]
    random_axes: list[Axis]
    axes: list[Axis]
    base_segments: list[tuple[tuple[int, tuple[float, ...]], ...]]
    """Per task: the profile without command axes (the sweep's command and steps, or the protocol)."""
    constraint_index: dict[tuple[int, int], dict[str, int]]
    """Per (task, robot): constraint name -> index in the task file's ``constraints``."""
    constraints: list[str]
    objectives: list[str]
    samples: int
    total: int = 0
    sizes: list[int] = field(default_factory=list)
    id: str = ""
    """SHA-256 of the sweep's content and its files: what a worker keys its compiled problems by."""

    def __post_init__(self) -> None:
        self.sizes = [len(d.values) for d in self.dims]
        self.total = math.prod(self.sizes) * self.samples
        digest = hashlib.sha256(self.spec.model_dump_json().encode())
        for sha in [r.sha256 for r in self.robots] + [t.sha256 for t in self.tasks]:
            digest.update(sha.encode())
        self.id = digest.hexdigest()

    # -- runs by index ------------------------------------------------------------------------
    def coordinates(self, index: int) -> tuple[list[int], int]:
        grid, sample = divmod(index, self.samples)
        digits = []
        for size in reversed(self.sizes):
            grid, d = divmod(grid, size)
            digits.append(d)
        return digits[::-1], sample

    def run(self, index: int) -> RunSpec:
        if not 0 <= index < self.total:
            raise IndexError(f"run {index} is not in this sweep of {self.total} runs")
        digits, sample = self.coordinates(index)
        chosen: dict[str, Any] = {d.name: d.values[k] for d, k in zip(self.dims, digits, strict=True)}
        values: list[tuple[str, Any]] = []
        by_axis: list[tuple[Axis, Any]] = []
        for axis in self.axes:
            if axis.grid is not None:
                v = chosen[axis.column]
            else:
                assert axis.draw is not None
                v = axis.draw(sample_rng(self.spec.seed, sample, axis.column))
            by_axis.append((axis, v))
            values.append((axis.column, v))
        task, robot = int(chosen["task"]), int(chosen["robot"])
        variant = tuple((a.target, a.what, v) for a, v in by_axis if a.variant)
        envelopes = tuple((a.what, float(v)) for a, v in by_axis if a.target == "margin" and not a.variant)
        start = tuple((a.what, float(v)) for a, v in by_axis if a.target == "start")
        poses: dict[str, list[float]] = {}
        for a, v in by_axis:
            if a.target == "pose":
                frame, dof = a.what
                poses.setdefault(frame, [0.0] * 6)[DOFS.index(dof)] += float(v)
        segments = self.base_segments[task]
        for a, v in by_axis:
            if a.target == "command" and a.what == "all":
                segments = v if v[0][0] else ((segments_steps(segments), v[0][1]),)
        for a, v in by_axis:
            if a.target == "command" and a.what != "all":
                k = DOFS.index(a.what)
                segments = tuple((n, (*c[:k], float(v), *c[k + 1 :])) for n, c in segments)
        weights = tuple((a.what, v) for a, v in by_axis if a.target == "weight")
        limits = tuple((a.what[0], a.what[1], float(v)) for a, v in by_axis if a.target == "limit")
        return RunSpec(
            index=index,
            sample=sample,
            task=task,
            robot=robot,
            backend=str(chosen["backend"]),
            mode=str(chosen["mode"]),
            variant=variant,
            start=start,
            pose=tuple((f, tuple(o)) for f, o in poses.items()),
            segments=segments,
            weights=weights,
            limits=limits,
            envelopes=envelopes,
            values=tuple(values),
        )

    def groups(self) -> Iterator[range]:
        """Ranges of run indices that share a compiled problem, in index order."""
        inner = self.group_size()
        for start in range(0, self.total, inner):
            yield range(start, start + inner)

    def group_size(self) -> int:
        """Runs per compiled problem (the length of every range of :meth:`groups`)."""
        n_variant = 3 + sum(1 for d in self.dims if d.axis is not None and d.axis.variant)
        return math.prod(self.sizes[n_variant:]) * self.samples

    def steps_total(self) -> int:
        """Control steps of all runs (from the profiles of the first run of each task)."""
        per_task = [segments_steps(s) for s in self.base_segments]
        if any(a.target == "command" and a.what == "all" for a in self.axes):
            return -1
        return int(self.total * (sum(per_task) / len(per_task)))

    # -- task variants -----------------------------------------------------------------------
    def task_variant(self, run: RunSpec) -> tuple[Task, dict[str, Any]]:
        """The run's task (the file's data with the run's bounds and margins) and that data."""
        file = self.tasks[run.task]
        source = file.source()
        data = source.data
        if run.variant:
            data = copy.deepcopy(data)
            where = self.constraint_index[(run.task, run.robot)]
            for kind, name, value in run.variant:
                entry = data["constraints"][where[name]]
                if kind == "bound":
                    entry.pop("lower", None)
                    entry.pop("upper", None)
                    entry["bound"] = copy.deepcopy(value)
                else:
                    entry["margin"] = value
            source = Source(source.file, data, source.positions)
        return Task(validate(TaskSpec, source), source), data


def segments_steps(segments: tuple[tuple[int, tuple[float, ...]], ...]) -> int:
    return sum(n for n, _ in segments)


# -- planning (validating every name against the robots and tasks) --------------------------------


class _Issues:
    def __init__(self, source: Source) -> None:
        self.source = source
        self.items: list[SpecIssue] = []

    def add(self, path: PathKey, message: str) -> None:
        self.items.append(self.source.issue(path, message))

    def raise_if_any(self) -> None:
        if self.items:
            raise SpecError(self.items)


def plan_sweep(path: str | Path) -> Plan:
    """Load a sweep file and check it against its robots and tasks: a :class:`Plan`, or a
    ``SpecError`` listing every problem (``file:line:col``; a problem of a robot or task file
    is reported in that file)."""
    spec, source = load_sweep(path)
    return make_plan(spec, source)


def make_plan(spec: SweepSpec, source: Source) -> Plan:
    from ccmc.backends import BACKENDS
    from ccmc.controller import Controller

    issues = _Issues(source)
    folder = Path(source.file).parent
    robots: list[RobotFile] = []
    tasks: list[TaskFile] = []
    file_errors: list[SpecIssue] = []
    readers: tuple[tuple[str, list[str], Any, list[Any]], ...] = (
        ("robots", spec.robots, RobotFile.read, robots),
        ("tasks", spec.tasks, TaskFile.read, tasks),
    )
    for key, files, reader, out in readers:
        for i, name in enumerate(files):
            try:
                out.append(reader(folder / name))
            except SpecError as exc:
                file_errors.extend(exc.issues)
            except (OSError, ValueError) as exc:
                issues.add((key, i), f"cannot read {name}: {exc}")
    if file_errors:
        raise SpecError(file_errors)
    for i, b in enumerate(spec.backends):
        if b not in BACKENDS:
            issues.add(
                ("backends", i) if len(spec.backends) > 1 else ("backends",),
                f"backend '{b}' does not exist{did_you_mean(b, list(BACKENDS))}; backends: {', '.join(BACKENDS)}",
            )
    issues.raise_if_any()
    loaded_robots = [r.load() for r in robots]
    loaded_tasks = [Task(validate(TaskSpec, t.source()), t.source()) for t in tasks]
    # profiles per task
    base_segments = []
    for i, task in enumerate(loaded_tasks):
        protocol = task.spec.protocol
        if spec.command is not None:
            if isinstance(spec.command, list) and spec.command and isinstance(spec.command[0], SegmentSpec):
                segs = _segments(spec.command, ())
            else:
                try:
                    segs = ((0, _vector(spec.command, ())),)
                except AxisValueError as exc:
                    issues.add(("command", *exc.path), str(exc))
                    continue
        elif protocol is not None:
            segs = ((0, tuple(float(v) for v in protocol.command)),)
        else:
            issues.add(("tasks", i), f"task '{task.name}' has no protocol: give the sweep a command and steps")
            continue
        if segs[0][0] == 0:
            steps = spec.steps if spec.steps is not None else (protocol.steps if protocol is not None else None)
            if steps is None:
                issues.add(("tasks", i), f"task '{task.name}' has no protocol: give the sweep steps")
                continue
            segs = ((steps, segs[0][1]),)
        base_segments.append(segs)
    issues.raise_if_any()
    # compile every task on every robot once, to learn the names
    constraint_index: dict[tuple[int, int], dict[str, int]] = {}
    objective_names: dict[tuple[int, int], dict[str, int]] = {}
    constraint_units: dict[tuple[int, int], dict[str, Any]] = {}
    for ti, task in enumerate(loaded_tasks):
        for ri, robot in enumerate(loaded_robots):
            try:
                ctrl = Controller(robot, task, "cvxpy", fallback=None)
            except CcmcError as exc:
                message = f"task '{task.name}' does not compile on robot '{robot.name}': {exc}"
                issues.add(("tasks", ti), message.replace("\n", "; "))
                continue
            objective_names[(ti, ri)] = {o.name: len(o.weights) for o in ctrl.compiled.objectives}
            constraint_index[(ti, ri)] = _constraint_index(robot, task, [c.name for c in ctrl.compiled.constraints])
            constraint_units[(ti, ri)] = {c.name: c for c in ctrl.compiled.constraints}
    issues.raise_if_any()
    axes = [
        _resolve_axis(i, a, issues, loaded_robots, loaded_tasks, objective_names, constraint_units)
        for i, a in enumerate(spec.axes)
    ]
    issues.raise_if_any()
    resolved = [a for a in axes if a is not None]
    dims = [
        Dimension("task", tuple(range(len(tasks)))),
        Dimension("robot", tuple(range(len(robots)))),
        Dimension("backend", tuple(spec.backends)),
    ]
    dims += [Dimension(a.column, a.grid, a) for a in resolved if a.grid is not None and a.variant]
    dims.append(Dimension("mode", tuple(spec.modes)))
    dims += [Dimension(a.column, a.grid, a) for a in resolved if a.grid is not None and not a.variant]
    total = math.prod(len(d.values) for d in dims) * spec.samples
    if total > MAX_SWEEP_RUNS:
        issues.add(
            ("axes",) if spec.axes else (),
            f"the sweep has {total:.3g} runs, more than {MAX_SWEEP_RUNS:.0e} (ccmc.limits.MAX_SWEEP_RUNS); split it",
        )
    for a in resolved:
        if a.column in RESERVED_COLUMNS or a.column.startswith(RESERVED_PREFIXES):
            issues.add(("axes", a.index, "name"), f"the column name '{a.column}' is taken; choose another name")
    issues.raise_if_any()
    constraints = sorted({n for names in constraint_index.values() for n in names})
    objectives = sorted({n for names in objective_names.values() for n in names})
    plan = Plan(
        spec=spec,
        name=spec.name or Path(source.file).stem,
        sweep_file=source.file,
        robots=robots,
        tasks=tasks,
        robot_names=[r.name for r in loaded_robots],
        task_names=[t.name for t in loaded_tasks],
        joint_names=[r.joint_names for r in loaded_robots],
        dims=dims,
        random_axes=[a for a in resolved if a.draw is not None],
        axes=resolved,
        base_segments=base_segments,
        constraint_index=constraint_index,
        constraints=constraints,
        objectives=objectives,
        samples=spec.samples,
    )
    _check_variants(plan, loaded_robots, issues)
    issues.raise_if_any()
    return plan


def _constraint_index(robot: Any, task: Task, names: list[str]) -> dict[str, int]:
    """Compiled constraint name -> its entry in the task file (entries that do not apply are skipped)."""
    from ccmc.compiler import compile_task

    spec = task.spec
    tagged = spec.model_copy(
        update={"constraints": [c.model_copy(update={"name": f"\0{i}"}) for i, c in enumerate(spec.constraints)]}
    )
    compiled = compile_task(robot, Task(spec=tagged, source=task.source))  # its folder: meshes
    # the compiler may add constraints of its own (a robot's joint locks), named as it names them
    return {
        name: int(c.name[1:]) for name, c in zip(names, compiled.constraints, strict=True) if c.name.startswith("\0")
    }


def _resolve_axis(
    i: int,
    axis: AxisSpec,
    issues: _Issues,
    robots: list[Any],
    tasks: list[Task],
    objectives: dict[tuple[int, int], dict[str, int]],
    constraints: dict[tuple[int, int], dict[str, Any]],
) -> Axis | None:
    at: PathKey = ("axes", i)
    target = axis.target
    what: Any = getattr(axis, target)
    numeric = True
    variant = target in VARIANT_TARGETS
    convert: _Unit
    if target in ("start", "limit"):
        joint = what if target == "start" else what.joint
        units = set()
        for r in robots:
            if joint not in r.joint_names:
                where = (*at, target) if target == "start" else (*at, "limit", "joint")
                issues.add(
                    where,
                    _unknown("joint", joint, f"robot '{r.name}'", r.joint_names),
                )
                return None
            units.add("mm" if r.prismatic[r.joint_names.index(joint)] else "rad")
        if len(units) > 1:
            issues.add(at, f"joint '{joint}' is prismatic on one robot and revolute on another: sweep them separately")
            return None
        convert = _scalar(units.pop())
        if target == "limit":
            what = (what.joint, what.side)
    elif target == "pose":
        for r in robots:
            if what.frame not in r.frames:
                issues.add(
                    (*at, "pose", "frame"),
                    _unknown("frame", what.frame, f"robot '{r.name}'", r.frames),
                )
                return None
        convert = _scalar(DOF_UNITS[DOFS.index(what.dof)])
        what = (what.frame, what.dof)
    elif target == "command":
        if what == "all":
            numeric = False
            convert = _Unit("mm", _segments)
            if axis.generator in ("grid", "log", "uniform", "normal"):
                issues.add(
                    (*at, axis.generator), "a command axis with 'all' takes values or choice (vectors or sequences)"
                )
                return None
        elif what in DOFS:
            convert = _scalar(DOF_UNITS[DOFS.index(what)])
        else:
            issues.add(
                (*at, "command"),
                f"unknown command DOF '{what}'{did_you_mean(what, list(DOFS))}; use one of {', '.join(DOFS)} or all",
            )
            return None
    elif target == "weight":
        sizes = set()
        for (ti, ri), names in objectives.items():
            if what not in names:
                issues.add(
                    (*at, "weight"),
                    _unknown(
                        "objective", what, f"task '{tasks[ti].name}' on robot '{robots[ri].name}'", names, "is not in"
                    ),
                )
                return None
            sizes.add(names[what])
        convert = _Unit("rad", _weight_converter(sizes))
    else:  # bound, margin
        terms: list[Any] = []
        for (ti, ri), names in constraints.items():
            if what not in names:
                issues.add(
                    (*at, target),
                    _unknown(
                        "constraint", what, f"task '{tasks[ti].name}' on robot '{robots[ri].name}'", names, "is not in"
                    ),
                )
                return None
            terms.append(names[what])
        slot = terms[0].bound_slot() if target == "bound" else None
        if target == "bound" and slot is None:
            issues.add((*at, "bound"), f"constraint '{what}' has no bound to vary")
            return None
        if target == "margin" and not all(hasattr(t, "margin") for t in terms):
            issues.add(
                (*at, "margin"),
                f"constraint '{what}' has no margin (rcm, keep-in and keep-out constraints have one)",
            )
            return None
        if target == "margin" and all(hasattr(t, "set_margin") for t in terms):
            # an envelope's margin is set on the compiled task per run (Controller.set_envelope)
            convert = _Unit("mm", _margin_converter)
            variant = False
        elif axis.random:
            issues.add(
                (*at, axis.generator),
                f"a {target} axis must be a grid (values, grid or log): each value compiles the task anew",
            )
            return None
        else:
            unit = slot.units[0] if slot is not None else "mm"
            convert = _Unit(unit, _bound_converter(unit, target))
    try:
        if axis.random:
            draw = random_draw(axis, convert)
            if target == "margin" and draw.kind == "normal" and not draw.low >= 0:
                raise AxisValueError("a margin is >= 0 (mm): give the normal a low of 0 or more", ("normal",))
            numeric = numeric and all(isinstance(v, float) for v in draw.choices)
            return Axis(i, axis.column, target, what, draw=draw, numeric=numeric, variant=variant)
        grid = tuple(grid_values(axis, convert))
        numeric = numeric and all(isinstance(v, float) for v in grid)
        return Axis(i, axis.column, target, what, grid=grid, numeric=numeric, variant=variant)
    except AxisValueError as exc:
        issues.add((*at, *exc.path), str(exc))
        return None


def _unknown(kind: str, name: str, where: str, names: Any, verb: str = "does not exist on") -> str:
    valid = list(names)
    return f"{kind} '{name}' {verb} {where}{did_you_mean(name, valid)}; {kind}s: {', '.join(valid)}"


def _weight_converter(sizes: set[int]) -> Any:
    from ccmc.errors import InputError
    from ccmc.values import importance

    def convert(value: Any, path: PathKey) -> Any:
        if isinstance(value, Relative) or (isinstance(value, list) and value and isinstance(value[0], SegmentSpec)):
            raise AxisValueError("a weight is a number from 0 (H = 1), H, M, L, or a list of them", path)
        for k in sizes:
            try:
                importance(value, k, "the objective")
            except InputError as exc:
                raise AxisValueError(str(exc), path) from None
        return float(value) if isinstance(value, int | float) else value

    return convert


def _margin_converter(value: Any, path: PathKey) -> float:
    """An envelope's margin: a number of mm (or text with a unit), from 0 to MAX_VALUE."""
    if isinstance(value, list | Relative):
        raise AxisValueError("a margin is a number of mm (or text with a unit, e.g. '2 mm')", path)
    x = number(value, "mm", path)
    if not 0 <= x <= MAX_VALUE:
        raise AxisValueError(f"a margin is from 0 to {MAX_VALUE:g} mm (ccmc.limits.MAX_VALUE), got {x:g}", path)
    return x


def _bound_converter(unit: str, target: str) -> Any:
    def convert(value: Any, path: PathKey) -> Any:
        if isinstance(value, Relative):
            if target == "margin":
                raise AxisValueError("a margin is a number (mm)", path)
            return value.model_dump(exclude_none=True)
        if isinstance(value, list):
            raise AxisValueError(f"a {target} value is a number or text with a unit", path)
        if isinstance(value, str):
            number(value, unit, path)  # checked; the task file reads it the same way
            return value
        x = number(value, unit, path)
        if x < 0:
            raise AxisValueError(f"a {target} must be >= 0, got {x:g}", path)
        return x

    return convert


def _check_variants(plan: Plan, robots: list[Any], issues: _Issues) -> None:
    """Compile every task variant (each bound and margin value) once: a value the task refuses
    is reported at the axis value."""
    from ccmc.controller import Controller

    seen: set[str] = set()
    for group in plan.groups():
        run = plan.run(group.start)
        key = _canonical(run.compile_key())
        if key in seen or not run.variant:
            continue
        seen.add(key)
        try:
            task, _ = plan.task_variant(run)
            Controller(robots[run.robot], task, "cvxpy", fallback=None)
        except CcmcError as exc:
            text = str(exc).replace("\n", "; ")
            values = ", ".join(f"{kind} of '{name}' = {value}" for kind, name, value in run.variant)
            axis = next(a for a in plan.axes if a.variant)
            issues.add(("axes", axis.index), f"{values}: task '{plan.task_names[run.task]}' refuses it: {text}")
