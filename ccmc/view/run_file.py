"""A run read back from its files for ``ccmc view``: the CSV, its JSON sidecar, the files they name.

The files come from anywhere (a colleague's run, a CI artifact), so nothing in them is trusted:

- each is read as a regular file of bounded size (``MAX_RUN_CSV_BYTES``, ``MAX_RUN_SIDECAR_BYTES``),
  must be UTF-8, and every value is checked where it is read: the CSV's header (``step``,
  ``status``, the joints, the commanded and achieved pose, ``solve_time_s``), every row's
  length, step number (1, 2, ... in order), status (one of ccmc's) and numbers (finite, at
  most ``MAX_VALUE``); the sidecar is strict JSON (no NaN, no duplicate keys) of the fields
  below. A problem is a :class:`~ccmc.errors.SpecError`, ``file:line:col: field: message``.
- the robot and task files the sidecar names are used only when they are ``.yaml`` / ``.yml``
  files inside the current folder or the run's folder (after resolving links and ``..``): a
  sidecar cannot make the view read, and embed in a page, another file of the machine.
  ``--robot`` / ``--task`` give them instead.
- the run must fit them: the CSV's joints are the robot's, as many rows as the sidecar's steps.

The CSV does not record which constraints blocked a step: they are found again by ccmc for
the first step of each stretch that is not ok, re-solved from the recorded joints and command.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ccmc.errors import CcmcError, InputError, SpecError, SpecIssue
from ccmc.kinematics.transforms import Array, pose_displacement
from ccmc.limits import MAX_RUN_CSV_BYTES, MAX_RUN_SIDECAR_BYTES, MAX_SPEC_NUMBER_CHARS, MAX_VALUE, MAX_VIEW_STEPS
from ccmc.result import STATUSES
from ccmc.robot import Robot
from ccmc.spec.files import UnreadableFileError, read_bounded
from ccmc.spec.loader import format_path
from ccmc.spec.text import cut
from ccmc.task_file import Task
from ccmc.view.scene import CAMERA_FRAME, GAZE_FRAME, Scene, known_frame, task_ports, task_regions

POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "rx_rad", "ry_rad", "rz_rad")
TRAILER = (*(f"commanded_{c}" for c in POSE_COLUMNS), *(f"achieved_{c}" for c in POSE_COLUMNS), "solve_time_s")
SPEC_SUFFIXES = (".yaml", ".yml")
MAX_CSV_ISSUES = 10
"""Most problems of a CSV listed in one error (the first ones, in file order)."""
FK_TOLERANCE = 1e-6
"""Largest difference (mm) between a recorded achieved position and the robot file's FK at the
recorded joints before the view warns that the robot file is not the run's."""


# -- the CSV ---------------------------------------------------------------------------------


@dataclass
class RunTable:
    """The rows of a run's CSV: per step the status, the joints after it, commanded and achieved poses."""

    file: str
    joint_names: tuple[str, ...]
    status: list[str]
    q: Array
    """(steps, n) joints after each step (mm, rad)."""
    commanded: Array
    """(steps, 6) commanded pose of the command frame, [x, y, z, rx, ry, rz] (mm, rad)."""
    achieved: Array

    @property
    def steps(self) -> int:
        return len(self.status)


def _issue(file: str, line: int, column: int, fld: str, message: str) -> SpecIssue:
    return SpecIssue(file, line, column, fld, message)


def _text(path: Path, limit: int, what: str) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes; SpecError naming it otherwise."""
    file = str(path)
    try:
        raw = read_bounded(path, limit)
    except UnreadableFileError as exc:
        message = exc.message
        if exc.too_large:
            message = f"{what} is larger than {limit} bytes (ccmc.limits), more than ccmc view reads"
        raise SpecError([_issue(file, 0, 0, "", message)]) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        message = f"byte 0x{raw[exc.start]:02x} is not UTF-8 text: not a file ccmc wrote"
        raise SpecError([_issue(file, line, column, "", message)]) from None


def _number(text: str) -> float | None:
    """``text`` as a finite float within MAX_VALUE, or None."""
    if len(text) > MAX_SPEC_NUMBER_CHARS:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if abs(value) <= MAX_VALUE else None  # NaN fails too


def read_table(path: str | Path) -> RunTable:
    """Read and check a run's CSV (see the module docstring); SpecError listing its first problems."""
    csv_path = Path(path)
    file = str(csv_path)
    text = _text(csv_path, MAX_RUN_CSV_BYTES, "the run CSV")
    if not text.strip():
        raise SpecError([_issue(file, 1, 1, "", "the file is empty; give a run CSV written by ccmc simulate")])
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    issues: list[SpecIssue] = []
    try:
        header = next(reader)
        fixed = len(TRAILER) + 2
        if len(header) <= fixed or header[:2] != ["step", "status"] or tuple(header[-len(TRAILER) :]) != TRAILER:
            shown = cut(",".join(header[:3]))
            expected = "step,status,<joints>,commanded_x_mm,...,achieved_rz_rad,solve_time_s (ccmc simulate --out)"
            raise SpecError(
                [_issue(file, 1, 1, "", f"not a ccmc run: the header starts {shown!r}; expected {expected}")]
            )
        joints = tuple(header[2 : -len(TRAILER)])
        width = len(header)
        statuses: list[str] = []
        values: list[list[float]] = []
        names = ["step", "status", *joints, *TRAILER]
        for row in reader:
            line = reader.line_num
            if not row:
                continue
            k = len(statuses) + 1
            if k > MAX_VIEW_STEPS:
                too_long = f"the run has more than {MAX_VIEW_STEPS} steps (ccmc.limits.MAX_VIEW_STEPS); simulate fewer"
                raise SpecError([_issue(file, line, 1, "", too_long)])
            if len(row) != width:
                short = f"the row has {len(row)} fields, the header {width} (a truncated or edited file?)"
                issues.append(_issue(file, line, 1, "", short))
            else:
                numbers = _row_numbers(row, names, file, line, k, issues)
                statuses.append(row[1])
                values.append(numbers)
            if len(issues) >= MAX_CSV_ISSUES:
                break
    except csv.Error as exc:
        issues.append(_issue(file, reader.line_num, 1, "", f"not valid CSV: {cut(str(exc))}"))
    if issues:
        raise SpecError(issues[:MAX_CSV_ISSUES])
    if not statuses:
        raise SpecError([_issue(file, 2, 1, "", "the run has no steps (only a header)")])
    data = np.array(values, dtype=float)
    n = len(joints)
    return RunTable(file, joints, statuses, data[:, :n], data[:, n : n + 6], data[:, n + 6 : n + 12])


def _row_numbers(
    row: list[str], names: list[str], file: str, line: int, k: int, issues: list[SpecIssue]
) -> list[float]:
    """The numbers of one data row (joints, poses; solve time dropped), each checked; problems to ``issues``."""

    def column(i: int) -> int:
        return sum(len(f) + 1 for f in row[:i]) + 1

    if row[0] != str(k):
        issues.append(_issue(file, line, 1, "step", f"is {cut(row[0])!r}, expected {k} (steps are 1, 2, ... in order)"))
    if row[1] not in STATUSES:
        issues.append(
            _issue(
                file, line, column(1), "status", f"{cut(row[1])!r} is not a ccmc status; one of {', '.join(STATUSES)}"
            )
        )
    out: list[float] = []
    for i in range(2, len(row) - 1):
        value = _number(row[i])
        if value is None:
            bad = f"{cut(row[i])!r} is not a finite number within {MAX_VALUE:g}"
            issues.append(_issue(file, line, column(i), cut(names[i]), bad))
            value = 0.0
        out.append(value)
    return out


# -- the sidecar -----------------------------------------------------------------------------


class RunSidecar(BaseModel):
    """The fields of a run's JSON sidecar (:meth:`ccmc.simulate.Trajectory.metadata`) the view reads."""

    model_config = ConfigDict(extra="ignore")

    task: str | None = Field(default=None, max_length=1000)
    task_file: str | None = Field(default=None, max_length=4096)
    robot: str | None = Field(default=None, max_length=1000)
    robot_file: str | None = Field(default=None, max_length=4096)
    command_frame: str | None = Field(default=None, max_length=1000)
    command: list[float] | list[list[float]] | None = None
    steps: int | None = Field(default=None, ge=0)
    mode: Literal["incremental", "closed-loop"] | None = None
    controller: str | None = Field(default=None, max_length=100)
    backend: str | None = Field(default=None, max_length=100)
    ccmc_version: str | None = Field(default=None, max_length=100)
    q0: list[float] | None = None
    joint_names: list[str] | None = None

    @field_validator("q0", "command", mode="before")
    @classmethod
    def _real_numbers(cls, value: Any) -> Any:
        def check(v: Any) -> None:
            if isinstance(v, list):
                for x in v:
                    check(x)
            elif isinstance(v, bool) or not isinstance(v, int | float) or not abs(v) <= MAX_VALUE:
                raise ValueError(f"must hold numbers (finite, within {MAX_VALUE:g}), got {cut(repr(v))}")

        check(value)
        return value


def _strict_json(text: str, file: str) -> Any:
    def refuse_constant(name: str) -> Any:
        raise ValueError(f"{name} is not a JSON number")

    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in items:
            if key in out:
                raise ValueError(f"the key {cut(key)!r} appears twice")
            out[key] = value
        return out

    try:
        return json.loads(text, parse_constant=refuse_constant, object_pairs_hook=pairs)
    except json.JSONDecodeError as exc:
        raise SpecError([_issue(file, exc.lineno, exc.colno, "", f"not valid JSON: {exc.msg}")]) from None
    except ValueError as exc:
        raise SpecError([_issue(file, 0, 0, "", f"not strict JSON: {cut(str(exc))}")]) from None
    except RecursionError:
        raise SpecError([_issue(file, 0, 0, "", "the JSON is nested too deeply to be a run's sidecar")]) from None


def read_sidecar(path: str | Path) -> RunSidecar:
    """Read and check a run's JSON sidecar; SpecError with the field of each problem."""
    file = str(path)
    data = _strict_json(_text(Path(path), MAX_RUN_SIDECAR_BYTES, "the sidecar"), file)
    if not isinstance(data, dict):
        raise SpecError([_issue(file, 1, 1, "", "the top level must be an object (a run's sidecar)")])
    try:
        return RunSidecar.model_validate(data)
    except ValidationError as exc:
        issues = []
        for err in exc.errors(include_url=False)[:MAX_CSV_ISSUES]:
            loc = [p for p in err["loc"] if not (isinstance(p, str) and p.startswith(("list[", "function-")))]
            issues.append(_issue(file, 0, 0, format_path(loc), cut(str(err["msg"]).removeprefix("Value error, "), 200)))
        raise SpecError(issues) from None


# -- the robot and task files it names ---------------------------------------------------------


def _inside(path: Path, folders: list[Path]) -> bool:
    return any(path == f or f in path.parents for f in folders)


def named_file(sidecar_file: str, kind: str, name: str | None, csv_path: Path) -> Path:
    """The robot or task file a sidecar names, if the view may read it (see the module docstring)."""
    fix = f"give the {kind} file with --{kind}"
    fld = f"{kind}_file"
    if not name:
        raise SpecError([_issue(sidecar_file, 0, 0, fld, f"the run names no {kind} file (built in Python?); {fix}")])
    given = Path(name)
    folders = []
    for folder in (Path.cwd(), csv_path.parent):
        try:
            folders.append(folder.resolve())
        except (OSError, RuntimeError):
            continue
    candidates = [given] if given.is_absolute() else [Path.cwd() / given, csv_path.parent / given]
    shown = cut(repr(name))
    for candidate in candidates:
        try:
            real = Path(os.path.realpath(candidate))
            exists = real.exists()
        except (OSError, ValueError):
            raise SpecError(
                [_issue(sidecar_file, 0, 0, fld, f"{shown} cannot be used as a file name; {fix}")]
            ) from None
        if not exists:
            continue
        if not _inside(real, folders):
            outside = f"{shown} is outside the current folder and the run's folder, where a run may name files; {fix}"
            raise SpecError([_issue(sidecar_file, 0, 0, fld, outside)])
        if real.suffix.lower() not in SPEC_SUFFIXES:
            raise SpecError(
                [_issue(sidecar_file, 0, 0, fld, f"{shown} is not a ccmc {kind} file (.yaml, .yml); {fix}")]
            )
        return real
    missing = f"{shown} not found (looked in the current folder and the run's folder); {fix}"
    raise SpecError([_issue(sidecar_file, 0, 0, fld, missing)])


# -- the run -----------------------------------------------------------------------------------


@dataclass
class RunFiles:
    """A run as read from its files: the table, the sidecar (if any), the robot and the task."""

    csv_path: Path
    table: RunTable
    sidecar: RunSidecar | None
    robot: Robot
    task: Task
    robot_file: Path
    task_file: Path
    notes: list[str] = field(default_factory=list)
    shown_files: tuple[str, str] = ("", "")
    """The robot and task files as the command line or the sidecar named them (for the page)."""


def read_run_files(csv_path: str | Path, robot: str | Path | None = None, task: str | Path | None = None) -> RunFiles:
    """Read a run (its CSV, the sidecar beside it) and load its robot and task (given, or named by the sidecar)."""
    from ccmc.robot_file import load_robot
    from ccmc.simulate import sidecar_path
    from ccmc.task_file import load_task

    path = Path(csv_path)
    table = read_table(path)
    side_path = sidecar_path(path)
    sidecar = read_sidecar(side_path) if os.path.lexists(side_path) else None
    notes: list[str] = []
    side_file = str(side_path)
    if sidecar is None:
        if robot is None or task is None:
            missing = " and ".join(f"--{k}" for k, v in (("robot", robot), ("task", task)) if v is None)
            raise InputError(f"{path}: no sidecar {side_path} names the run's robot and task files; give {missing}")
        notes.append(f"no sidecar ({side_path.name}): the run is taken to start at the robot's home pose")
    named = {"robot": sidecar.robot_file if sidecar else None, "task": sidecar.task_file if sidecar else None}
    robot_path = Path(robot) if robot is not None else named_file(side_file, "robot", named["robot"], path)
    task_path = Path(task) if task is not None else named_file(side_file, "task", named["task"], path)
    r = load_robot(robot_path)
    t = load_task(task_path)
    if table.joint_names != r.joint_names:
        raise InputError(
            f"{path} has joints ({', '.join(cut(j) for j in table.joint_names)}), the robot file {robot_path} has "
            f"({', '.join(r.joint_names)}): not this run's robot; give it with --robot"
        )
    if sidecar is not None:
        _check_sidecar(sidecar, side_file, table, r, t, notes)
    shown = (
        str(robot) if robot is not None else str(named["robot"]),
        str(task) if task is not None else str(named["task"]),
    )
    return RunFiles(path, table, sidecar, r, t, robot_path, task_path, notes, shown)


def _check_sidecar(side: RunSidecar, file: str, table: RunTable, robot: Robot, task: Task, notes: list[str]) -> None:
    if side.steps is not None and side.steps != table.steps:
        mismatch = f"is {side.steps}, but the CSV has {table.steps} steps: one is truncated or from another run"
        raise SpecError([_issue(file, 0, 0, "steps", mismatch)])
    if side.joint_names is not None and tuple(side.joint_names) != table.joint_names:
        raise SpecError([_issue(file, 0, 0, "joint_names", "are not the CSV's joints: not this run's sidecar")])
    if side.q0 is not None and len(side.q0) != robot.n:
        raise SpecError([_issue(file, 0, 0, "q0", f"has {len(side.q0)} values, the robot {robot.n} joints")])
    if side.command_frame is not None and side.command_frame != task.spec.command:
        notes.append(
            f"the run's command frame is {side.command_frame!r}, the task file's {task.spec.command!r}: "
            "the task file may not be the run's"
        )
    if side.robot is not None and side.robot != robot.name:
        notes.append(f"the run's robot is {side.robot!r}, the robot file's {robot.name!r}")
    if side.task is not None and side.task != task.name:
        notes.append(f"the run's task is {side.task!r}, the task file's {task.name!r}")


def _commands(run: RunFiles, q0: Array) -> Array:
    """(steps, 6) the command each step was sent: the sidecar's (incremental mode, when it has
    them), else from the recorded poses as :func:`ccmc.simulate.simulate` made it."""
    from ccmc.simulate import pose_matrix

    table, side, robot = run.table, run.sidecar, run.robot
    mode = side.mode if side is not None else None
    if mode == "incremental" and side is not None and side.command is not None:
        arr = np.array(side.command, dtype=float)
        if arr.shape == (6,):
            return np.tile(arr, (table.steps, 1))
        if arr.shape == (table.steps, 6):
            return arr
    start = robot.fk(q0, run.task.spec.command)
    out = np.empty((table.steps, 6))
    for k in range(table.steps):
        before = start if k == 0 else pose_matrix(table.commanded[k - 1])
        current = start if k == 0 else pose_matrix(table.achieved[k - 1])
        target = pose_matrix(table.commanded[k])
        out[k] = pose_displacement(current if mode == "closed-loop" else before, target)
    return out


def _diagnosed(run: RunFiles, q: Array, notes: list[str]) -> tuple[list[str], list[tuple[str, ...]]]:
    """Messages and blocking rows of the first step of each stretch that is not ok, found by
    re-solving it from the recorded joints and command with the run's controller settings."""
    from ccmc.backends import BACKENDS, DEFAULT_BACKEND
    from ccmc.controller import Controller

    table, side = run.table, run.sidecar
    steps = table.steps
    messages = [""] * steps
    blocking: list[tuple[str, ...]] = [()] * steps
    firsts = [k for k in range(steps) if table.status[k] != "ok" and (k == 0 or table.status[k - 1] != table.status[k])]
    if not firsts:
        return messages, blocking
    if side is None or side.controller != "ccmc" or side.mode is None:
        notes.append(
            "the blocking constraints are not shown: the sidecar does not say the run's ccmc controller and mode"
        )
        return messages, blocking
    backend = side.backend if side.backend in BACKENDS else DEFAULT_BACKEND
    try:
        ctrl = Controller(run.robot, run.task, backend=backend)
    except CcmcError as exc:
        notes.append(f"the blocking constraints are not shown: the task does not build a controller ({cut(str(exc))})")
        return messages, blocking
    commands = _commands(run, q[0])
    for k in firsts:
        res = ctrl.step(q[k], commands[k])
        if res.status != table.status[k]:
            notes.append(
                f"step {k + 1}: re-solved it is {res.status}, not {table.status[k]} as recorded (another ccmc "
                "version or backend?): its message and blocking constraints are not shown"
            )
            continue
        messages[k], blocking[k] = res.message, tuple(res.blocking)
    return messages, blocking


def scene_from_run(
    csv_path: str | Path,
    *,
    robot: str | Path | None = None,
    task: str | Path | None = None,
    camera_frame: str | None = CAMERA_FRAME,
    gaze_frame: str | None = GAZE_FRAME,
) -> Scene:
    """The scene of a run written by ``ccmc simulate`` (its CSV, and the sidecar beside it).

    ``robot`` and ``task`` replace the files the sidecar names. The notes of the scene say what
    could not be checked (a robot file whose kinematics do not give the recorded poses, ...).
    """
    return run_scene(read_run_files(csv_path, robot, task), camera_frame=camera_frame, gaze_frame=gaze_frame)


def run_scene(run: RunFiles, *, camera_frame: str | None = CAMERA_FRAME, gaze_frame: str | None = GAZE_FRAME) -> Scene:
    """The scene of a run read by :func:`read_run_files`: its poses, and the blocking constraints
    of each stretch that is not ok found again (:func:`_diagnosed`)."""
    from ccmc.compiler import compile_task
    from ccmc.simulate import pose_matrix

    table, side, r = run.table, run.sidecar, run.robot
    notes = run.notes
    q0 = r.check_q(side.q0) if side is not None and side.q0 is not None else np.array(r.home)
    q = np.vstack([q0, table.q])
    frame = r.check_frame(run.task.spec.command)
    start = r.fk(q0, frame)
    worst, at = 0.0, 0
    for k in range(table.steps):
        gap = float(np.linalg.norm(r.fk(table.q[k], frame)[:3, 3] - pose_matrix(table.achieved[k])[:3, 3]))
        if gap > worst:
            worst, at = gap, k + 1
    if worst > FK_TOLERANCE:
        notes.append(
            f"the robot file's kinematics put the command frame up to {worst:.3g} mm from the recorded achieved "
            f"pose (step {at}): the robot file may have changed since the run, or not be its robot"
        )
    messages, blocking = _diagnosed(run, q, notes)
    compiled = compile_task(r, run.task)
    info = {
        "run": run.csv_path.name,
        "mode": side.mode if side is not None and side.mode else "",
        "controller": side.controller if side is not None and side.controller else "",
        "backend": side.backend if side is not None and side.backend else "",
        "task file": run.shown_files[1],
        "robot file": run.shown_files[0],
        "run by ccmc": side.ccmc_version if side is not None and side.ccmc_version else "",
    }
    return Scene(
        robot=r,
        task=run.task.name,
        command_frame=frame,
        q=q,
        status=list(table.status),
        message=messages,
        blocking=blocking,
        commanded=np.vstack([start[:3, 3], table.commanded[:, :3]]),
        achieved=np.vstack([start[:3, 3], table.achieved[:, :3]]),
        ports=task_ports(compiled),
        regions=task_regions(compiled),
        camera_frame=known_frame(r, camera_frame),
        gaze_frame=known_frame(r, gaze_frame),
        info={k: v for k, v in info.items() if v},
        notes=notes,
    ).check()
