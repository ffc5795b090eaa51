"""A run read back from its files for ``ccmc view``: the CSV, its JSON sidecar, the files they name.

The files come from anywhere (a colleague's run, a CI artifact), so nothing in them is trusted:

- the CSV and the sidecar are read by :mod:`ccmc.view.run_data`, every value checked;
- the robot and task files the sidecar names are used only when they are ``.yaml`` / ``.yml``
  files inside the current folder or the run's folder (after resolving links and ``..``): a
  sidecar cannot make the view read, and embed in a page, another file of the machine.
  ``--robot`` / ``--task`` give them instead.
- the run must fit them: the CSV's joints are the robot's, as many rows as the sidecar's steps.

The CSV does not record which constraints blocked a step: they are found again by ccmc for
the first step of each stretch that is not ok, re-solved from the recorded joints and command.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccmc.errors import CcmcError, InputError, SpecError
from ccmc.kinematics.transforms import Array, pose_displacement
from ccmc.robot import Robot
from ccmc.spec.text import cut
from ccmc.task_file import Task
from ccmc.view.envelopes import task_envelopes
from ccmc.view.run_data import RunSidecar, RunTable, issue, read_sidecar, read_table
from ccmc.view.scene import CAMERA_FRAME, GAZE_FRAME, Scene, drawn_scene

SPEC_SUFFIXES = (".yaml", ".yml")
FK_TOLERANCE = 1e-6
"""Largest difference (mm) between a recorded achieved position and the robot file's FK at the
recorded joints before the view warns that the robot file is not the run's."""


# -- the robot and task files it names ---------------------------------------------------------


def _inside(path: Path, folders: list[Path]) -> bool:
    return any(path == f or f in path.parents for f in folders)


def named_file(sidecar_file: str, kind: str, name: str | None, csv_path: Path) -> Path:
    """The robot or task file a sidecar names, if the view may read it (see the module docstring)."""
    fix = f"give the {kind} file with --{kind}"
    fld = f"{kind}_file"
    if not name:
        raise SpecError([issue(sidecar_file, 0, 0, fld, f"the run names no {kind} file (built in Python?); {fix}")])
    given = Path(name)
    folders = []
    for folder in (Path.cwd(), csv_path.parent):
        try:
            folders.append(folder.resolve())
        except (OSError, RuntimeError):
            continue
    candidates = [given] if given.is_absolute() else [Path.cwd() / given, csv_path.parent / given]
    shown = cut(repr(name))
    outside = False
    for candidate in candidates:
        try:
            real = Path(os.path.realpath(candidate))
            if not _inside(real, folders):  # refused whether it exists or not: nothing is learnt of it
                outside = True
                continue
            exists = real.is_file()
        except (OSError, ValueError):
            unusable = f"{shown} cannot be used as a file name; {fix}"
            raise SpecError([issue(sidecar_file, 0, 0, fld, unusable)]) from None
        if not exists:
            continue
        if real.suffix.lower() not in SPEC_SUFFIXES:
            not_ours = f"{shown} is not a ccmc {kind} file (.yaml, .yml); {fix}"
            raise SpecError([issue(sidecar_file, 0, 0, fld, not_ours)])
        return real
    if outside:
        refused = f"{shown} is outside the current folder and the run's folder, where a run may name files; {fix}"
        raise SpecError([issue(sidecar_file, 0, 0, fld, refused)])
    missing = f"{shown} not found (looked in the current folder and the run's folder); {fix}"
    raise SpecError([issue(sidecar_file, 0, 0, fld, missing)])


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
        raise SpecError([issue(file, 0, 0, "steps", mismatch)])
    if side.joint_names is not None and tuple(side.joint_names) != table.joint_names:
        raise SpecError([issue(file, 0, 0, "joint_names", "are not the CSV's joints: not this run's sidecar")])
    if side.q0 is not None and len(side.q0) != robot.n:
        raise SpecError([issue(file, 0, 0, "q0", f"has {len(side.q0)} values, the robot {robot.n} joints")])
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
    from ccmc.controller import Controller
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
    controller = Controller(r, run.task)  # the ports and envelopes, and their clearances
    envelopes = task_envelopes(controller, q)
    info = {
        "run": run.csv_path.name,
        "mode": side.mode if side is not None and side.mode else "",
        "controller": side.controller if side is not None and side.controller else "",
        "backend": side.backend if side is not None and side.backend else "",
        "task file": run.shown_files[1],
        "robot file": run.shown_files[0],
        "run by ccmc": side.ccmc_version if side is not None and side.ccmc_version else "",
    }
    return drawn_scene(
        r,
        controller,
        envelopes,
        task=run.task.name,
        command_frame=frame,
        q=q,
        status=list(table.status),
        message=messages,
        blocking=blocking,
        commanded=np.vstack([start[:3, 3], table.commanded[:, :3]]),
        achieved=np.vstack([start[:3, 3], table.achieved[:, :3]]),
        info=info,
        notes=notes,
        camera_frame=camera_frame,
        gaze_frame=gaze_frame,
    )
