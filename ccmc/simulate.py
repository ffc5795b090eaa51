"""The Section V loop: run a task on a robot for a command profile, record a :class:`Trajectory`.

Each iteration reads the step's command, calls ``controller.step(q, command)`` and
integrates ``q <- q + dq`` (dq is zero on a step that does not move). Two modes:

* ``incremental`` (the paper's): the command is the profile's per-step displacement in the
  current command frame, so linearization and constraint slack accumulate as drift.
* ``closed-loop``: the desired pose of the command frame is integrated from the profile,
  ``T_des <- T_des @ exp(dx)``, and each step commands the remaining pose error
  ``pose_displacement(T_current, T_des)``, so drift is corrected.

In both modes the recorded *commanded* pose is that integrated desired pose, so tracking
errors of the two modes are comparable. Units: mm, rad, seconds.
"""

from __future__ import annotations

import csv
import io
import json
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, cast

import numpy as np

from ccmc.controller import Controller
from ccmc.errors import InputError, unknown_name
from ccmc.kinematics.transforms import Array, inverse, pose_displacement, rotation_from_vector, rotation_vector
from ccmc.limits import MAX_STEPS, MAX_VALUE
from ccmc.output import Outputs, strict_json
from ccmc.result import MOVING, StepResult
from ccmc.robot import Robot
from ccmc.task_file import Task

Mode = Literal["incremental", "closed-loop"]
MODES: tuple[str, ...] = ("incremental", "closed-loop")
CONTROLLERS: tuple[str, ...] = ("ccmc", "pinv")
"""Controller kinds: the constrained controller, or the pseudoinverse baseline of eq. (1)."""

AT_LIMIT_TOL = 1e-6
"""A joint within this distance of a limit (mm or rad) counts as at the limit."""

POSE_DOFS = ("x", "y", "z", "rx", "ry", "rz")
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "rx_rad", "ry_rad", "rz_rad")

StepCallback = Callable[[int, Array, Array, StepResult], None]
"""``on_step(step, q_before, command, result)``: called after every step (``step`` from 1)."""


class StepController(Protocol):
    """Anything with ``step(q, command) -> StepResult``: :class:`ccmc.Controller`, the baseline."""

    def step(self, q: Any, command: Any) -> StepResult: ...


def make_controller(kind: str, robot: Robot, task: Task, backend: str | None = None) -> StepController:
    """``ccmc`` (the constrained controller, with ``backend``) or ``pinv`` (the eq. 1 baseline)."""
    if kind == "ccmc":
        return Controller(robot, task) if backend is None else Controller(robot, task, backend=backend)
    if kind == "pinv":
        from ccmc.baseline import PinvController

        return PinvController(robot, task)
    raise InputError(unknown_name("controller", kind, CONTROLLERS))


def describe_controller(ctrl: StepController) -> tuple[str, str | None]:
    """(kind, backend name) of a controller object, for the run's sidecar."""
    if isinstance(ctrl, Controller):
        return "ccmc", str(getattr(ctrl.backend, "name", type(ctrl.backend).__name__))
    return str(getattr(ctrl, "kind", type(ctrl).__name__)), None


def displaced(T: Array, dx: Array) -> Array:
    """``T`` moved by the body displacement ``dx = [v, w]`` (mm, rad): ``T @ [R(w) | v]``.

    The inverse of :func:`ccmc.kinematics.transforms.pose_displacement`:
    ``pose_displacement(T, displaced(T, dx)) == dx``.
    """
    step = np.eye(4)
    step[:3, :3] = rotation_from_vector(dx[3:])
    step[:3, 3] = dx[:3]
    return T @ step


def pose_vector(T: Array) -> Array:
    """``[x, y, z, rx, ry, rz]`` of a pose: position (mm) and rotation vector (rad), base coordinates."""
    out = np.empty(6)
    out[:3] = T[:3, 3]
    out[3:] = rotation_vector(T[:3, :3])
    return out


def pose_matrix(v: Array) -> Array:
    """The 4x4 pose of ``[x, y, z, rx, ry, rz]`` (inverse of :func:`pose_vector`)."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(v[3:])
    T[:3, 3] = v[:3]
    return T


@dataclass(frozen=True)
class Stop:
    """Where a run stopped being ok: the first step whose status is not ``ok``, and why."""

    step: int
    status: str
    message: str
    blocking: tuple[str, ...]
    q: Array
    at_limits: tuple[tuple[str, str, float], ...]
    """(joint, 'lower' | 'upper', limit) for every joint at a limit at the start of that step."""

    def describe(self) -> str:
        """One line: step, status, the joints at their limits and the result's message."""
        text = f"step {self.step}: {self.status}"
        if self.at_limits:
            text += "; joints at limits: " + ", ".join(f"{j} ({side} {v:g})" for j, side, v in self.at_limits)
        if self.message:
            text += f"; {self.message}"
        return text


@dataclass(frozen=True)
class TrackingError:
    """Per-step distance of a frame from its desired pose: position (mm) and rotation angle (rad)."""

    position: Array
    rotation: Array

    def max_until(self, steps: int) -> tuple[float, float]:
        """Largest errors over the first ``steps`` steps (0 if there are none)."""
        if steps <= 0:
            return 0.0, 0.0
        return float(np.max(self.position[:steps])), float(np.max(self.rotation[:steps]))


@dataclass
class Trajectory:
    """A simulated run: per step (index k = step k+1) the joints after it, poses, results.

    ``desired[k]`` / ``achieved[k]`` are 4x4 poses of the command frame in base coordinates
    after step k+1; ``commands[k]`` is what the controller was sent (the profile in
    incremental mode, the pose error in closed-loop mode).
    """

    robot: Robot
    task: Task
    mode: Mode
    controller: str
    backend: str | None
    profile: Array
    q0: Array
    q: Array
    commands: Array
    desired: Array
    achieved: Array
    results: list[StepResult] = field(default_factory=list)
    stage_names: list[str] | None = None
    """A staged task (:func:`simulate_stages`): the stage each step ran in; None otherwise."""
    finished: bool | None = None
    """A staged task: whether its last stage ended (rather than the step cap); None otherwise."""

    def stage_spans(self) -> list[tuple[str, int, int]]:
        """A staged run's stages in order: (name, first step, last step), steps from 1; [] otherwise."""
        spans: list[tuple[str, int, int]] = []
        for k, name in enumerate(self.stage_names or []):
            if spans and spans[-1][0] == name:
                spans[-1] = (name, spans[-1][1], k + 1)
            else:
                spans.append((name, k + 1, k + 1))
        return spans

    @property
    def steps(self) -> int:
        return len(self.results)

    @property
    def command_frame(self) -> str:
        return self.task.spec.command

    @property
    def statuses(self) -> list[str]:
        return [r.status for r in self.results]

    @property
    def status_counts(self) -> dict[str, int]:
        return dict(Counter(self.statuses))

    @property
    def ok_steps(self) -> int:
        return sum(r.ok for r in self.results)

    @property
    def dq(self) -> Array:
        """(steps, n) executed joint displacements (zero rows for steps that did not move)."""
        return np.array([r.dq for r in self.results]).reshape(self.steps, self.robot.n)

    @property
    def solve_times(self) -> Array:
        return np.array([r.solve_time for r in self.results])

    @property
    def step_times(self) -> Array:
        return np.array([r.step_time for r in self.results])

    def q_before(self, k: int) -> Array:
        """Joints at the start of step index k (0-based)."""
        return self.q0 if k == 0 else self.q[k - 1]

    def stop(self) -> Stop | None:
        """The first step that is not ``ok``, with the joints at a limit from q; None if all are ok."""
        for k, r in enumerate(self.results):
            if not r.ok:
                q = self.q_before(k)
                at: list[tuple[str, str, float]] = []
                for j, name in enumerate(self.robot.joint_names):
                    if abs(q[j] - self.robot.lower[j]) <= AT_LIMIT_TOL:
                        at.append((name, "lower", float(self.robot.lower[j])))
                    elif abs(q[j] - self.robot.upper[j]) <= AT_LIMIT_TOL:
                        at.append((name, "upper", float(self.robot.upper[j])))
                return Stop(k + 1, r.status, r.message, r.blocking, q.copy(), tuple(at))
        return None

    def poses(self, frame: str) -> Array:
        """(steps, 4, 4) achieved poses of any robot frame, from the recorded q."""
        self.robot.check_frame(frame)
        if frame == self.command_frame:
            return self.achieved
        return np.array([self.robot.fk(q, frame) for q in self.q]).reshape(self.steps, 4, 4)

    def offset(self, frame: str) -> Array:
        """Constant transform command frame -> ``frame``; InputError if they are not rigidly attached."""
        T0c = self.robot.fk(self.q0, self.command_frame)
        T0f = self.robot.fk(self.q0, frame)
        offset = inverse(T0c) @ T0f
        for q in self.q[-1:] if self.steps else []:
            later = inverse(self.robot.fk(q, self.command_frame)) @ self.robot.fk(q, frame)
            if not np.allclose(later, offset, atol=1e-9):
                raise InputError(
                    f"frame '{frame}' moves relative to the command frame '{self.command_frame}', so it has no "
                    f"desired pose; use the command frame or a frame mounted on the same link"
                )
        return offset

    def desired_poses(self, frame: str) -> Array:
        """(steps, 4, 4) desired poses of ``frame``, rigidly attached to the command frame."""
        if frame == self.command_frame:
            return self.desired
        return self.desired @ self.offset(frame)

    def start_pose(self, frame: str) -> Array:
        return self.robot.fk(self.q0, frame)

    def tracking_error(self, frame: str | None = None) -> TrackingError:
        """Distance of ``frame`` (default: the command frame) from its desired pose, per step."""
        frame = frame or self.command_frame
        des, ach = self.desired_poses(frame), self.poses(frame)
        position = np.linalg.norm(ach[:, :3, 3] - des[:, :3, 3], axis=1)
        rotation = np.array(
            [np.linalg.norm(rotation_vector(d[:3, :3].T @ a[:3, :3])) for d, a in zip(des, ach, strict=True)]
        )
        return TrackingError(position.reshape(self.steps), rotation.reshape(self.steps))

    def motion(self, frame: str | None = None) -> tuple[Array, Array]:
        """Desired and achieved motion of ``frame`` from its start, in the start frame's axes.

        Two (steps, 6) arrays ``[x, y, z, rx, ry, rz]`` (mm, rad): ``pose_displacement(T_0, T_k)``,
        the quantity Fig. 3 plots for the gaze frame.
        """
        frame = frame or self.command_frame
        T0 = self.start_pose(frame)
        des = np.array([pose_displacement(T0, T) for T in self.desired_poses(frame)]).reshape(self.steps, 6)
        ach = np.array([pose_displacement(T0, T) for T in self.poses(frame)]).reshape(self.steps, 6)
        return des, ach

    # -- files -----------------------------------------------------------------------------
    def columns(self) -> list[str]:
        return [
            "step",
            "status",
            *self.robot.joint_names,
            *(f"commanded_{c}" for c in POSE_COLUMNS),
            *(f"achieved_{c}" for c in POSE_COLUMNS),
            "solve_time_s",
        ]

    def metadata(self) -> dict[str, Any]:
        """What the JSON sidecar holds: enough to trace and rerun the run."""
        from ccmc import __version__

        stop = self.stop()
        constant = bool(len(self.profile)) and bool(np.all(self.profile == self.profile[0]))
        return {
            "task": self.task.name,
            "task_file": self.task.source.file if self.task.source else None,
            "robot": self.robot.name,
            "robot_file": self.robot.source or None,
            "command_frame": self.command_frame,
            "command": self.profile[0].tolist() if constant else self.profile.tolist(),
            "steps": self.steps,
            "mode": self.mode,
            "controller": self.controller,
            "backend": self.backend,
            "ccmc_version": __version__,
            "q0": self.q0.tolist(),
            "joint_names": list(self.robot.joint_names),
            "joint_units": ["mm" if p else "rad" for p in self.robot.prismatic],
            "status_counts": self.status_counts,
            "stop": None if stop is None else {"step": stop.step, "status": stop.status, "message": stop.message},
            "columns": self.columns(),
            **(
                {
                    "stages": [{"name": n, "first_step": a, "last_step": b} for n, a, b in self.stage_spans()],
                    "finished": self.finished,
                }
                if self.stage_names is not None
                else {}
            ),
        }

    def csv_text(self) -> str:
        """The run as CSV text: a header row, then one row per step (numbers to 17 digits)."""
        buffer = io.StringIO(newline="")
        writer = csv.writer(buffer)
        writer.writerow(self.columns())
        for k, r in enumerate(self.results):
            values = [*self.q[k], *pose_vector(self.desired[k]), *pose_vector(self.achieved[k]), r.solve_time]
            writer.writerow([k + 1, r.status, *(f"{v:.17g}" for v in values)])
        return buffer.getvalue()

    def metadata_text(self) -> str:
        """The JSON sidecar's text (strict JSON)."""
        return strict_json(self.metadata()) + "\n"

    def write(self, path: str | Path, *, outputs: Outputs | None = None) -> tuple[Path, ...]:
        """Write the CSV (one row per step) and its JSON sidecar (same name, ``.json``).

        Both are written whole or not at all (:class:`ccmc.output.Outputs`): a failure leaves
        any previous files in place. When ``path`` is a stream (``/dev/stdout``, a pipe) the
        CSV goes there and no sidecar is written. With ``outputs`` the files join that set
        and are renamed into place by its ``commit``; otherwise they are committed here.
        Returns the files written: the CSV, then the sidecar if there is one.
        """
        if outputs is None:
            with Outputs() as own:
                written = self.write(path, outputs=own)
                own.commit()
            return written
        csv_path = Path(path)
        files = [csv_path]
        if csv_path not in outputs:  # else the caller has added (checked) it already
            outputs.add(csv_path, "the run CSV")
        if not outputs.is_stream(csv_path):
            json_path = sidecar_path(csv_path)
            if json_path == csv_path:
                raise InputError(f"the run CSV {csv_path} and its JSON sidecar would be one file; name the CSV *.csv")
            if json_path not in outputs:
                outputs.add(json_path, "the run's JSON sidecar")
            outputs.write_text(json_path, self.metadata_text())
            files.append(json_path)
        outputs.write_text(csv_path, self.csv_text())
        return tuple(files)


def sidecar_path(csv_path: str | Path) -> Path:
    """``run.csv`` -> ``run.json``; InputError for a path without a file name (``''``, ``/``, ``..``)."""
    path = Path(csv_path)
    if path.name in ("", ".", ".."):
        raise InputError(f"{str(path)!r} is not a file name; give the run's CSV a name, e.g. run.csv")
    return path.with_suffix(".json")


@dataclass(frozen=True)
class RunRecord:
    """A run read back from its CSV and sidecar (see :meth:`Trajectory.write`)."""

    meta: dict[str, Any]
    step: Array
    status: list[str]
    q: Array
    commanded: Array
    achieved: Array
    solve_time: Array


def read_run(path: str | Path) -> RunRecord:
    """Read a run's CSV (and its JSON sidecar if present)."""
    csv_path = Path(path)
    with csv_path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise InputError(f"{csv_path}: empty file; expected a run written by ccmc simulate")
    header, body = rows[0], rows[1:]
    if header[:2] != ["step", "status"] or header[-1] != "solve_time_s":
        raise InputError(f"{csv_path}: not a ccmc run (header starts {header[:2]}); write one with ccmc simulate")
    n = len(header) - 2 - 12 - 1
    data = np.array([[float(v) for v in row[2:]] for row in body]).reshape(len(body), n + 13)
    sidecar = sidecar_path(csv_path)
    meta = json.loads(sidecar.read_text()) if sidecar.exists() else {}
    return RunRecord(
        meta=meta,
        step=np.array([int(row[0]) for row in body]),
        status=[row[1] for row in body],
        q=data[:, :n],
        commanded=data[:, n : n + 6],
        achieved=data[:, n + 6 : n + 12],
        solve_time=data[:, n + 12],
    )


def command_profile(task: Task, steps: int | None = None, command: Sequence[float] | Array | None = None) -> Array:
    """(steps, 6) per-step commands: the arguments, else the task's ``protocol`` section.

    InputError when ``steps`` is not a whole number in 1..MAX_STEPS, or the command is not 6
    finite numbers (or one row of 6 per step); the message names the first bad value.
    """
    protocol = task.spec.protocol
    staged = (
        "; it has stages: run them with ccmc.simulate.simulate_stages (ccmc simulate does), or give steps and "
        "a command to run its base task"
        if task.spec.stages
        else ""
    )
    if steps is None:
        if protocol is None:
            raise InputError(f"task '{task.name}' has no protocol section; give the number of steps (--steps){staged}")
        steps = protocol.steps
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer):
        raise InputError(f"steps must be a whole number, got {type(steps).__name__} {steps!r:.40}")
    if steps < 1:
        raise InputError(f"steps must be >= 1, got {steps}")
    if steps > MAX_STEPS:
        shown = steps if steps < 10**18 else "more than 10^18"
        raise InputError(f"steps must be at most {MAX_STEPS} (ccmc.limits.MAX_STEPS), got {shown}")
    if command is None:
        if protocol is None:
            raise InputError(
                f"task '{task.name}' has no protocol section; give the command (--command x,y,z,rx,ry,rz){staged}"
            )
        command = protocol.command
    expected = "6 finite numbers x, y, z, rx, ry, rz (mm, rad), e.g. [1, 0, 0, 0, 0, 0], or one such row per step"
    try:
        arr = np.asarray(command, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"the command must be {expected}; got {type(command).__name__} {command!r:.60}") from None
    per_step = arr.shape != (6,)
    if not per_step:
        arr = np.tile(arr, (steps, 1))
    if arr.shape != (steps, 6):
        raise InputError(f"the command must be {expected} ({steps} rows); got an array of shape {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        k, i = (int(v) for v in bad[0])
        where = f"step {k + 1}: " if per_step else ""
        raise InputError(f"the command must be {expected}; {where}{POSE_DOFS[i]} is {arr[k, i]}")
    big = np.argwhere(np.abs(arr) > MAX_VALUE)
    if len(big):  # a controller refuses it (invalid-input); the desired pose would overflow
        k, i = (int(v) for v in big[0])
        where = f"step {k + 1}: " if per_step else ""
        raise InputError(
            f"the command must be within ±{MAX_VALUE:g} (mm, rad; ccmc.limits.MAX_VALUE); "
            f"{where}{POSE_DOFS[i]} is {arr[k, i]:g}"
        )
    return arr


def simulate(
    robot: Robot,
    task: Task,
    *,
    steps: int | None = None,
    command: Sequence[float] | Array | None = None,
    mode: str = "incremental",
    controller: str | StepController = "ccmc",
    backend: str | None = None,
    q0: Array | None = None,
    on_step: StepCallback | None = None,
    diagnose_every: bool = False,
) -> Trajectory:
    """Run ``task`` on ``robot`` from ``q0`` (default: the robot's home) and record it.

    ``steps`` and ``command`` default to the task's protocol; ``command`` may also be a
    (steps, 6) profile. ``controller`` is a kind from :data:`CONTROLLERS` or any object
    with ``step(q, command)``. ``on_step(step, q_before, command, result)`` is called after
    each step (for progress bars and logs). The constrained controller diagnoses the first
    infeasible step of a stretch (``result.blocking``); the steps after it, until one is not
    infeasible, skip that elastic re-solve unless ``diagnose_every`` (it repeats the same
    answer when q and the command do not change, and costs more than the step).
    """
    if mode not in MODES:
        raise InputError(f"mode '{mode}' does not exist; modes: {', '.join(MODES)}")
    profile = command_profile(task, steps, command)
    frame = robot.check_frame(task.spec.command)
    ctrl = make_controller(controller, robot, task, backend) if isinstance(controller, str) else controller
    kind, backend_name = describe_controller(ctrl)
    q = robot.check_q(robot.home if q0 is None else q0).copy()
    start = q.copy()
    n_steps = len(profile)
    qs = np.empty((n_steps, robot.n))
    sent = np.empty((n_steps, 6))
    desired = np.empty((n_steps, 4, 4))
    achieved = np.empty((n_steps, 4, 4))
    results: list[StepResult] = []
    T_current = robot.fk(q, frame)
    T_desired = T_current
    closed = mode == "closed-loop"
    toggle = isinstance(ctrl, Controller) and ctrl.diagnose_infeasible and not diagnose_every
    try:
        for k in range(n_steps):
            T_desired = displaced(T_desired, profile[k])
            cmd = pose_displacement(T_current, T_desired) if closed else profile[k]
            q_before = q
            res = ctrl.step(q_before, cmd)
            if toggle:
                assert isinstance(ctrl, Controller)
                ctrl.diagnose_infeasible = res.status != "infeasible"
            if res.status in MOVING:
                q = q_before + res.dq
                T_current = robot.fk(q, frame)
            qs[k] = q
            sent[k] = cmd
            desired[k] = T_desired
            achieved[k] = T_current
            results.append(res)
            if on_step is not None:
                on_step(k + 1, q_before, cmd, res)
    finally:
        if toggle:
            assert isinstance(ctrl, Controller)
            ctrl.diagnose_infeasible = True
    return Trajectory(
        robot=robot,
        task=task,
        mode=cast(Mode, mode),
        controller=kind,
        backend=backend_name,
        profile=profile,
        q0=start,
        q=qs,
        commands=sent,
        desired=desired,
        achieved=achieved,
        results=results,
    )


def stage_step_cap(task: Task) -> int | None:
    """The most steps a staged task can take (the sum of its stages' ``steps``), or None when a
    stage has no step count (it ends on ``until`` alone)."""
    counts = [stage.steps for stage in task.spec.stages]
    return None if any(c is None for c in counts) else sum(c for c in counts if c is not None)


def simulate_stages(
    robot: Robot,
    task: Task,
    *,
    steps: int | None = None,
    command: Sequence[float] | Array | None = None,
    backend: str | None = None,
    q0: Array | None = None,
    on_step: StepCallback | None = None,
) -> Trajectory:
    """Run a staged task's stages in order (:class:`ccmc.stages.StagedController`) and record it.

    Each step sends the current stage's command (its ``command``, a step towards its ``goal``,
    or ``command`` if given, for every stage) and adds ``dq`` (nothing moves on a step that is
    not ok); stages switch when they end. The run stops when the last stage ends, or after
    ``steps`` steps (default: the sum of the stages' ``steps``; InputError when a stage has
    none). The recorded commanded pose integrates the commands sent (as in incremental mode);
    ``stage_names`` says which stage each step ran in, ``finished`` whether the last one ended.
    """
    from ccmc.stages import StagedController

    if not task.spec.stages:
        raise InputError(f"task '{task.name}' has no stages; run it with simulate()")
    cap = steps if steps is not None else stage_step_cap(task)
    if cap is None:
        open_ended = next(s.name for s in task.spec.stages if s.steps is None)
        raise InputError(
            f"stage '{open_ended}' of task '{task.name}' has no steps (it ends on until alone): give the most "
            "steps to run (--steps N)"
        )
    command_profile(task, cap, [0.0] * 6 if command is None else command)  # checks the count and the command
    fixed = None if command is None else np.asarray(command, dtype=float)
    frame = robot.check_frame(task.spec.command)
    options = {} if backend is None else {"backend": backend}
    staged = StagedController(robot, task, **options)
    q = robot.check_q(robot.home if q0 is None else q0).copy()
    start = q.copy()
    qs, sent, desired, achieved = (
        np.empty((cap, robot.n)),
        np.empty((cap, 6)),
        np.empty((cap, 4, 4)),
        np.empty((cap, 4, 4)),
    )
    results: list[StepResult] = []
    names: list[str] = []
    T_current = robot.fk(q, frame)
    T_desired = T_current
    finished = False
    for k in range(cap):
        s = staged.step(q, fixed)
        if s.finished:
            finished = True
            break
        T_desired = displaced(T_desired, s.command)
        q_before = q
        if s.result.status in MOVING:
            q = q_before + s.result.dq
            T_current = robot.fk(q, frame)
        qs[k], sent[k], desired[k], achieved[k] = q, s.command, T_desired, T_current
        results.append(s.result)
        names.append(s.stage)
        if on_step is not None:
            on_step(k + 1, q_before, s.command, s.result)
    else:
        finished = staged.ended(q)
    n = len(results)
    return Trajectory(
        robot=robot,
        task=task,
        mode="incremental",
        controller="ccmc",
        backend=describe_controller(staged.base)[1],
        profile=sent[:n].copy(),
        q0=start,
        q=qs[:n].copy(),
        commands=sent[:n].copy(),
        desired=desired[:n].copy(),
        achieved=achieved[:n].copy(),
        results=results,
        stage_names=names,
        finished=finished,
    )
