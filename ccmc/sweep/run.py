"""One run of a sweep: prepare its controller (once per compiled problem), run it, make its row.

A run is ``ccmc.simulate.simulate`` on the run's task variant and robot, from its start
joints, with its command profile, mode and backend. Its row holds the run's parameters and
what it did: the step count per status, the first step that was not ok (status, message,
blocking rows), the command frame's tracking errors, how short the motion fell of the
commanded one, per hard constraint the smallest margin (``Controller.margins`` at each executed
dq) and the largest nonlinear violation, per objective the largest weighted residual, and
solve-time statistics. A run that raises, cannot reach its start pose or runs out of time is
a row too, with ``error`` and ``error_kind`` and the figures of the steps it made.

Runs are independent of each other and of where they run: each starts with a fresh backend
(no warm start carried from the run before), the task's weights, envelope margins and the
robot's limits set anew, so that a run gives the same row, bit for bit, in any batch, worker or order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccmc.checker import margins as step_margins
from ccmc.kinematics.transforms import Array, pose_displacement, rotation_vector
from ccmc.result import MOVING, STATUSES, StepResult
from ccmc.robot import Robot
from ccmc.sweep.plan import Plan, RunSpec

TIMING_COLUMNS = ("solve_time_median_s", "solve_time_p99_s", "solve_time_max_s", "step_time_mean_s", "run_time_s")
"""Columns measured in time: the only ones that differ between two runs of the same sweep."""

ERROR_KINDS = ("exception", "timeout", "start", "compile", "worker-died")
"""``error_kind`` of a row whose run did not finish: the run raised, ran out of time, could not
reach its start pose, its task variant did not compile, or the worker running it died twice."""

TRANSLATION_SCALE = math.pi / 180.0
"""How ``shortfall`` weighs mm against rad (eq. 21's scale: 1 mm like 1 degree)."""


def status_column(status: str) -> str:
    return "steps_" + status.replace("-", "_")


@dataclass
class Prepared:
    """A compiled problem, ready for runs: its robot, controller, and what each run resets."""

    robot: Robot
    controller: Any
    weights: dict[str, Array]
    limits: tuple[Array, Array]
    envelopes: dict[str, float] = field(default_factory=dict)
    """The task's margin (mm) of each keep-in / keep-out constraint, set anew before each run."""
    error: str = ""
    """Why the controller could not be built (every run of it is then an error row)."""


def prepare(plan: Plan, run: RunSpec) -> Prepared:
    """Build the robot and controller of ``run``'s compiled problem (``error`` set on failure)."""
    from ccmc.controller import Controller

    robot = plan.robots[run.robot].load()
    try:
        task, _ = plan.task_variant(run)
        controller = Controller(robot, task, run.backend)
    except Exception as exc:  # a bad variant or backend: every run of it is a row that says so
        return Prepared(robot, None, {}, robot.limits, error=f"{type(exc).__name__}: {exc}")
    weights = {o.name: np.array(o.weights) for o in controller.compiled.objectives}
    envelopes = {}
    for name in controller.envelope_names:  # keep-in / keep-out terms (they have a margin)
        term: Any = controller.compiled.constraint(name)
        envelopes[name] = float(term.margin)
    return Prepared(robot, controller, weights, robot.limits, envelopes)


class _TimeoutError(Exception):
    pass


class _Recorder:
    """The ``on_step`` callback of a run: everything its row needs, step by step."""

    def __init__(self, robot: Robot, controller: Any, frame: str, profile: Array, q0: Array, timeout: float) -> None:
        self.robot = robot
        self.controller = controller
        self.frame = frame
        self.profile = profile
        self.deadline = time.perf_counter() + timeout
        self.T0 = robot.fk(q0, frame)
        self.T_desired = self.T0
        self.T_achieved = self.T0
        self.statuses: list[str] = []
        self.first_bad: StepResult | None = None
        self.first_bad_step = 0
        self.margins: dict[str, float] = {}
        self.nonlinear: dict[str, float] = {}
        self.residuals: dict[str, float] = {}
        self.solve: list[float] = []
        self.step: list[float] = []
        self.position: list[float] = []
        self.rotation: list[float] = []

    def __call__(self, step: int, q_before: Array, command: Array, result: StepResult) -> None:
        k = step - 1
        self.statuses.append(result.status)
        self.solve.append(result.solve_time)
        self.step.append(result.step_time)
        self.T_desired = self.T_desired @ _pose_step(self.profile[k])
        if result.status in MOVING:
            q = q_before + result.dq
            self.T_achieved = self.robot.fk(q, self.frame)
            # Controller.margins(q_before, command, dq) without loading the step's problem again:
            # it is still loaded at this step's (q, command) (tests/test_sweep.py checks they agree)
            for name, slack in step_margins(self.controller.problem, result.dq).items():
                self.margins[name] = min(slack, self.margins.get(name, math.inf))
            for name, amount in result.nonlinear.items():
                self.nonlinear[name] = max(amount, self.nonlinear.get(name, -math.inf))
            for name, residual in result.residuals.items():
                self.residuals[name] = max(residual, self.residuals.get(name, -math.inf))
        if result.status != "ok" and self.first_bad is None:
            self.first_bad, self.first_bad_step = result, step
        d, a = self.T_desired, self.T_achieved
        self.position.append(float(np.linalg.norm(a[:3, 3] - d[:3, 3])))
        self.rotation.append(float(np.linalg.norm(rotation_vector(d[:3, :3].T @ a[:3, :3]))))
        if time.perf_counter() > self.deadline:
            raise _TimeoutError


def _pose_step(dx: Array) -> Array:
    from ccmc.kinematics.transforms import rotation_from_vector

    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(dx[3:])
    T[:3, 3] = dx[:3]
    return T


def execute(plan: Plan, run: RunSpec, prepared: Prepared, extra_on_step: Any = None) -> dict[str, Any]:
    """Run ``run`` on its prepared controller; its row (never raises for the run's own faults).

    ``extra_on_step``: also called after every step, as ``simulate``'s ``on_step`` (a step log)."""
    from ccmc.backends import make_backend
    from ccmc.simulate import simulate
    from ccmc.sweep.start import StartError, start_joints

    t0 = time.perf_counter()
    row = base_row(plan, run)
    if prepared.controller is None:
        return finish(row, None, "compile", prepared.error, t0)
    robot, ctrl = prepared.robot, prepared.controller
    recorder: _Recorder | None = None
    try:
        lo, hi = (np.array(x) for x in prepared.limits)
        for joint, side, value in run.limits:
            (lo if side == "lower" else hi)[robot.joint_index(joint)] = value
        robot.set_limits(lo, hi)
        for name, weights in prepared.weights.items():
            ctrl.compiled.objective(name).set_weights(weights)
        for name, value in run.weights:
            ctrl.set_weights(name, value)
        margins = prepared.envelopes | dict(run.envelopes)
        for name, margin in margins.items():
            ctrl.set_envelope(name, margin=margin)
        ctrl.backend = make_backend(run.backend, ctrl.compiled)  # no warm start from another run
        q0 = start_joints(robot, run.start, run.pose)
        row["q0"] = [float(v) for v in q0]
        profile = run.profile()
        recorder = _Recorder(robot, ctrl, ctrl.task.spec.command, profile, q0, plan.spec.timeout)
        on_step: Any = recorder
        if extra_on_step is not None:

            def on_step(step: int, q_before: Array, command: Array, result: StepResult) -> None:
                extra_on_step(step, q_before, command, result)
                recorder(step, q_before, command, result)

        simulate(robot, ctrl.task, command=profile, steps=len(profile), mode=run.mode, controller=ctrl, q0=q0,
                 on_step=on_step)  # fmt: skip
    except _TimeoutError:
        done = len(recorder.statuses) if recorder else 0
        text = (
            f"the run took longer than the timeout ({plan.spec.timeout:g} s); stopped after {done} of {run.steps} steps"
        )
        return finish(row, recorder, "timeout", text, t0)
    except StartError as exc:
        return finish(row, recorder, "start", str(exc), t0)
    except Exception as exc:
        return finish(row, recorder, "exception", f"{type(exc).__name__}: {exc}", t0)
    return finish(row, recorder, None, None, t0)


def base_row(plan: Plan, run: RunSpec) -> dict[str, Any]:
    """The row's parameter columns."""
    row: dict[str, Any] = {
        "index": run.index,
        "key": run.key(plan),
        "sample": run.sample,
        "task": plan.task_names[run.task],
        "robot": plan.robot_names[run.robot],
        "backend": run.backend,
        "mode": run.mode,
    }
    axes = {a.column: a for a in plan.axes}
    for column, value in run.values:
        row[column] = float(value) if axes[column].numeric else text_value(value)
    row["q0"] = None
    row["steps"] = run.steps
    return row


def text_value(value: Any) -> str:
    """A non-numeric axis value as its column shows it: text as it is, anything else as JSON."""
    import json

    def plain(v: Any) -> Any:
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        return v

    return value if isinstance(value, str) else json.dumps(plain(value), separators=(",", ":"))


def finish(
    row: dict[str, Any], rec: _Recorder | None, kind: str | None, error: str | None, t0: float
) -> dict[str, Any]:
    """Fill the outcome columns from what the recorder saw (nothing: a run that made no step)."""
    statuses = rec.statuses if rec is not None else []
    planned = int(row["steps"])
    row["steps_run"] = len(statuses)
    for status in STATUSES:
        row[status_column(status)] = statuses.count(status)
    row["steps_other"] = len(statuses) - row["steps_ok"] - row["steps_infeasible"]
    row["ok_fraction"] = row["steps_ok"] / planned if planned else 0.0
    bad = rec.first_bad if rec is not None else None
    row["first_bad_step"] = rec.first_bad_step if bad is not None and rec is not None else None
    row["first_bad_status"] = bad.status if bad is not None else None
    row["first_bad_message"] = bad.message if bad is not None else None
    row["first_bad_blocking"] = list(bad.blocking) if bad is not None else None
    if rec is not None and statuses:
        tracked = (rec.first_bad_step - 1) if bad is not None else len(statuses)
        row["track_max_mm"] = max(rec.position[:tracked], default=0.0)
        row["track_max_rad"] = max(rec.rotation[:tracked], default=0.0)
        row["track_final_mm"] = rec.position[-1]
        row["track_final_rad"] = rec.rotation[-1]
        row["shortfall"] = _shortfall(rec)
        solve = np.array(rec.solve)
        row["solve_time_median_s"] = float(np.median(solve))
        row["solve_time_p99_s"] = float(np.percentile(solve, 99))
        row["solve_time_max_s"] = float(solve.max())
        row["step_time_mean_s"] = float(np.mean(rec.step))
    for name, value in (rec.margins if rec is not None else {}).items():
        row[f"margin.{name}"] = value
    for name, value in (rec.nonlinear if rec is not None else {}).items():
        row[f"nonlinear.{name}"] = value
    for name, value in (rec.residuals if rec is not None else {}).items():
        row[f"residual.{name}"] = value
    row["error"] = error
    row["error_kind"] = kind
    row["run_time_s"] = time.perf_counter() - t0
    return row


def _shortfall(rec: _Recorder) -> float | None:
    """1 - (achieved . desired) / |desired|^2 of the command frame's motion from its start (eq. 21 scale)."""
    scale = np.array([TRANSLATION_SCALE] * 3 + [1.0] * 3)
    desired = pose_displacement(rec.T0, rec.T_desired) * scale
    achieved = pose_displacement(rec.T0, rec.T_achieved) * scale
    size = float(desired @ desired)
    if size < 1e-24:
        return None
    return 1.0 - float(achieved @ desired) / size


def error_row(plan: Plan, index: int, kind: str, error: str) -> dict[str, Any]:
    """The row of a run that no worker could finish (``worker-died``), made by the driver."""
    return finish(base_row(plan, plan.run(index)), None, kind, error, time.perf_counter())


RowCallback = Callable[[dict[str, Any]], None]
