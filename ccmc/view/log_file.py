"""A step log read back for ``ccmc view``: its steps, and the scene and envelopes each recorded.

A step log (``ccmc simulate --log``, or :class:`ccmc.steplog.StepLog` around any loop) holds per
step its input joints ``q``, command, status, message and ``dq``, and, for a task with
envelopes or scene frames, the scene poses and each envelope's margin, on/off and pose in
effect for the step. It is read by the step-log reader with the checks ``ccmc replay`` makes
(:func:`ccmc.steplog.read_log`: every line's chain and the closing record, every field; a
keyed log with its key), the whole log before any file it names is read; its robot and task
files are found and checked as replay finds them (:func:`ccmc.steplog.sources.load_sources`).

The scene's states are the start (the first step's ``q``) and the joints after each step,
``q + dq`` (held where a step's ``q`` is not joints, a refused input). A step's *commanded*
point is where its command would take the command frame from its own ``q``; the *achieved* one
is the frame after the step. Each state draws the scene and envelopes of its step (the start:
of the first step), as the controller had them (:func:`~ccmc.view.envelopes.envelopes_per_state`).
The blocking rows of an infeasible step are the ones its logged message names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError, SpecError, SpecIssue
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_VALUE, MAX_VIEW_LOG_BYTES, MAX_VIEW_STEPS
from ccmc.robot import Robot
from ccmc.simulate import displaced
from ccmc.steplog.files import UnusableFileError, check_regular, open_regular
from ccmc.steplog.reader import read_log
from ccmc.steplog.records import LoggedStep, LogHeader, Where
from ccmc.steplog.sources import load_sources, shown_path
from ccmc.task_file import Task
from ccmc.view.envelopes import envelopes_per_state
from ccmc.view.scene import CAMERA_FRAME, GAZE_FRAME, Scene, drawn_scene

if TYPE_CHECKING:
    from ccmc.controller import Controller

BLOCKING = "; blocking: "
"""What separates an infeasible step's message from its blocking rows (``Controller.step``)."""


def is_step_log(path: str | Path) -> bool:
    """Whether ``path`` holds a step log rather than a run's CSV: its first character (after
    white space) opens a JSON object, as a log's header does (a run's CSV starts ``step,``)."""
    try:
        with open_regular(Path(path)) as handle:
            head = handle.read(256)
    except (UnusableFileError, OSError):
        return False  # the run's reader says what is wrong with the file
    return head.lstrip()[:1] == b"{"


@dataclass
class LogRun:
    """A step log as read for a view: its checked header and steps, the robot and the task."""

    file: str
    header: LogHeader
    steps: list[LoggedStep]
    complete: bool
    """The log proved it is whole (its chain and closing record); False only with ``allow_unproven``."""
    robot: Robot
    task: Task
    robot_file: Path
    task_file: Path
    notes: list[str] = field(default_factory=list)
    shown_files: tuple[str, str] = ("", "")
    """The robot and task files as the command line or the log named them (for the page)."""


def read_log_run(
    path: str | Path,
    robot: str | Path | None = None,
    task: str | Path | None = None,
    *,
    key: bytes | None = None,
    allow_unproven: bool = False,
) -> LogRun:
    """Read and check a step log whole, then load the robot and task it names (or ``robot``, ``task``).

    :class:`~ccmc.steplog.LogIntegrityError` for a log that is not whole as written (unless
    ``allow_unproven`` lets a log without its closing record through, noted), a located
    :class:`~ccmc.errors.SpecError` for a malformed one, or one of more than MAX_VIEW_STEPS
    steps or MAX_VIEW_LOG_BYTES bytes.
    """
    file = str(path)
    try:
        size = check_regular(Path(file)).st_size
    except UnusableFileError as exc:
        raise SpecError([SpecIssue(file, 0, 0, "", f"cannot read the step log: {exc}")]) from None
    if size > MAX_VIEW_LOG_BYTES:
        big = f"the step log is {size} bytes, more than ccmc view reads ({MAX_VIEW_LOG_BYTES}, ccmc.limits)"
        raise SpecError([SpecIssue(file, 0, 0, "", big)])
    header, reader = read_log(file, key=key, allow_unproven=allow_unproven)
    steps: list[LoggedStep] = []
    with reader:
        for step in reader:
            if len(steps) == MAX_VIEW_STEPS:
                many = f"the log has more than {MAX_VIEW_STEPS} steps (ccmc.limits.MAX_VIEW_STEPS): too many to view"
                raise Where(file, step.line).error("", many)
            steps.append(step)
    if not steps:
        raise SpecError([SpecIssue(file, 2, 1, "", "the log has no steps: nothing to view")])
    notes = list(reader.notes)
    loaded = load_sources(header, file, robot, task, notes)
    shown = tuple(
        str(given) if given is not None else shown_path(logged.path) if logged is not None else ""
        for given, logged in ((robot, header.robot), (task, header.task))
    )
    return LogRun(file, header, steps, bool(reader.complete), loaded.robot, loaded.task, loaded.robot_file,
                  loaded.task_file, notes, (shown[0], shown[1]))  # fmt: skip


def scene_from_log(
    path: str | Path,
    *,
    robot: str | Path | None = None,
    task: str | Path | None = None,
    key: bytes | None = None,
    allow_unproven: bool = False,
    camera_frame: str | None = CAMERA_FRAME,
    gaze_frame: str | None = GAZE_FRAME,
) -> Scene:
    """The scene of a step log (``ccmc simulate --log``, :class:`ccmc.steplog.StepLog`): every
    logged step's joints, status and blocking rows, and per step the scene poses and envelopes
    it recorded (see the module docstring).

    ``robot`` and ``task`` replace the files the log names; ``key`` is a keyed log's key;
    ``allow_unproven`` views a log that cannot prove it is complete (no closing record: a run
    that crashed), with a note. The notes of the scene say what could not be checked.
    """
    run = read_log_run(path, robot, task, key=key, allow_unproven=allow_unproven)
    return log_scene(run, camera_frame=camera_frame, gaze_frame=gaze_frame)


def log_scene(run: LogRun, *, camera_frame: str | None = CAMERA_FRAME, gaze_frame: str | None = GAZE_FRAME) -> Scene:
    """The scene of a log read by :func:`read_log_run`."""
    from ccmc.controller import Controller
    from ccmc.steplog.replay import check_objectives

    r, header, steps = run.robot, run.header, run.steps
    notes = run.notes
    controller = Controller(r, run.task)  # the ports and envelopes, and their clearances; nothing is solved
    check_objectives(controller, header)
    frame = r.check_frame(run.task.spec.command)
    q, commanded, achieved = _states(run, frame, notes)
    envelopes = envelopes_per_state(controller, q, _recorded_envelopes(run, controller, notes))
    numbers = f"{steps[0].step} to {steps[-1].step}"
    info = {
        "log": Path(run.file).name,
        "log steps": "" if steps[0].step == 1 else f"{numbers} (the view's steps 1 to {len(steps)})",
        "log chain": _chain(run),
        "controller": "ccmc",
        "backend": header.backend,
        "task file": run.shown_files[1],
        "robot file": run.shown_files[0],
        "run by ccmc": header.ccmc,
    }
    return drawn_scene(
        r,
        controller,
        envelopes,
        task=run.task.name,
        command_frame=frame,
        q=q,
        status=[s.status for s in steps],
        message=[s.message for s in steps],
        blocking=[_blocking(s) for s in steps],
        commanded=commanded,
        achieved=achieved,
        info=info,
        notes=notes,
        camera_frame=camera_frame,
        gaze_frame=gaze_frame,
    )


def _chain(run: LogRun) -> str:
    header = run.header
    if header.format_version == 1:
        return "format 1: no hash chain (completeness and order not proven)"
    if not run.complete:
        return f"{header.hash}: NOT proven complete (no closing record; see the notes)"
    return f"{header.hash}: every line chained, closing record verified"


def _joints(robot: Robot, step: LoggedStep, file: str) -> Array | None:
    """The step's input joints; None for a refused input that is not the robot's joints."""
    if isinstance(step.q, str) or step.q.shape != (robot.n,) or not np.all(np.abs(step.q) <= MAX_VALUE):
        if step.status == "invalid-input":
            return None
        raise Where(file, step.line).error("q", f"must be {robot.n} finite numbers within {MAX_VALUE:g}")
    return np.asarray(step.q, dtype=float)


def _states(run: LogRun, frame: str, notes: list[str]) -> tuple[Array, Array, Array]:
    """The joints of each state (the start, after each step) and the command frame's commanded
    and achieved positions (states, 3), as the module docstring says."""
    r, steps = run.robot, run.steps
    q = np.empty((len(steps) + 1, r.n))
    commanded = np.empty((len(steps) + 1, 3))
    start = _joints(r, steps[0], run.file)
    if start is None:
        notes.append("the first step's q is not the robot's joints (a refused input): the start is the robot's home")
        start = np.array(r.home, dtype=float)
    q[0] = start
    commanded[0] = r.fk(start, frame)[:3, 3]
    moved: list[int] = []
    for k, step in enumerate(steps, start=1):
        before = _joints(r, step, run.file)
        if before is None:
            q[k] = q[k - 1]  # held
            commanded[k] = r.fk(q[k], frame)[:3, 3]
            continue
        if k > 1 and not np.array_equal(before, q[k - 1]):
            moved.append(step.step)
        after = before + step.dq
        if not np.all(np.abs(after) <= MAX_VALUE):
            raise Where(run.file, step.line).error("dq", f"q + dq is not finite or beyond {MAX_VALUE:g}")
        q[k] = after
        target = _target(r, before, step.command, frame)
        commanded[k] = target if target is not None else r.fk(after, frame)[:3, 3]
    achieved = np.array([r.fk(qk, frame)[:3, 3] for qk in q])
    if moved:
        notes.append(
            f"{len(moved)} steps start from other joints than the step before left them (first: step {moved[0]}): "
            "the joints were measured or set between steps; each state is a step's own q + dq"
        )
    return q, commanded, achieved


def _target(robot: Robot, q: Array, command: Array | str, frame: str) -> Array | None:
    """Where ``command`` takes the command frame from its pose at ``q`` (mm); None if it cannot."""
    if isinstance(command, str) or command.shape != (6,) or not np.all(np.abs(command) <= MAX_VALUE):
        return None
    p = displaced(robot.fk(q, frame), command)[:3, 3]
    return p if np.all(np.abs(p) <= MAX_VALUE) else None


def _recorded_envelopes(run: LogRun, controller: Controller, notes: list[str]) -> Callable[[int], None]:
    """``apply(k)`` for :func:`envelopes_per_state`: set the controller's scene and envelopes as
    step ``k`` (state 0: step 1) recorded them; a record the task refuses is a located error."""
    steps = run.steps
    compiled = controller.compiled
    unrecorded = [s.step for s in steps if s.envelopes is None]
    if unrecorded and (compiled.scene or controller.envelope_names):
        notes.append(
            f"{len(unrecorded)} steps record no envelope state (first: step {unrecorded[0]}; a format-1 log?): "
            "they keep the state before them (at the start, the task file's)"
        )
    applied: list[dict[str, Any] | None] = [None]

    def apply(k: int) -> None:
        step = steps[max(k - 1, 0)]
        state = step.envelopes
        if state is None or state == applied[0]:
            return
        try:
            controller.change_envelopes(state.get("scene"), state.get("envelopes"))
        except InputError as exc:
            raise Where(run.file, step.line).error("envelopes", str(exc)) from None
        applied[0] = state

    return apply


def _blocking(step: LoggedStep) -> tuple[str, ...]:
    """The blocking rows an infeasible step's message names (``...; blocking: row; row``)."""
    if step.status != "infeasible" or BLOCKING not in step.message:
        return ()
    return tuple(row for row in step.message.split(BLOCKING, 1)[1].split("; ") if row)
