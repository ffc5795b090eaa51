"""The upright camera of Section VI: projected angle, its linearization, the term in the runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ccmc import Controller, Robot, SpecError, TaskSpec, compile_task, load_task
from ccmc.kinematics.transforms import elementary
from ccmc.terms.upright import angle_gradient, projected_angle

TASKS = Path(__file__).resolve().parents[1] / "tasks"
UP = np.array([0.0, 0.0, 1.0])
VIEW_TASKS = ["translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze"]

UPRIGHT_BOUND = 0.01
"""rad (0.57 deg): largest projected-angle error over the Section V runs with the term on.
Measured: <= 0.0015 rad on translate-gaze, 0.0058 rad on rotate-view (plrcm-distal)."""
DRIFT = 0.05
"""rad: translate-gaze without the term drifts past this (measured 0.064 rad on plrcm, 0.21 on plrcm-distal)."""


def horizon_errors(robot: Robot, task_file: Path) -> tuple[np.ndarray, int]:
    """Per step of the task's protocol from home: the projected angle minus its reference.

    The reference is 0 (upright), except on rotate-view, whose command turns the horizon on
    purpose: there it is the start angle minus the commanded roll so far. Stops at the first
    step that does not move (q would not change again). Returns (errors, moving steps).
    """
    task = load_task(task_file)
    assert task.spec.protocol is not None
    command = np.array(task.spec.protocol.command)
    controller = Controller(robot, task)
    q = robot.home.copy()
    phi0 = projected_angle(robot.fk(q, "gaze")[:3, :3], UP)
    errors = []
    moved = 0
    for k in range(1, task.spec.protocol.steps + 1):
        result = controller.step(q, command)
        if not result.moved:
            break
        moved += 1
        q = q + result.dq
        phi = projected_angle(robot.fk(q, "gaze")[:3, :3], UP)
        reference = phi0 - k * command[5] if task.spec.command == "gaze" else 0.0
        errors.append(math.remainder(phi - reference, 2 * math.pi))
    return np.abs(np.array(errors)), moved


def test_angle_is_zero_at_home_and_turns_against_a_roll(plrcm: Robot) -> None:
    R = plrcm.fk(plrcm.home, "gaze")[:3, :3]
    assert projected_angle(R, UP) == pytest.approx(0.0, abs=1e-12)
    for a in (0.3, -1.0, 2.5):
        rolled = R @ elementary("rz", a)[:3, :3]
        assert projected_angle(rolled, UP) == pytest.approx(-a, abs=1e-12)


def test_gradient_matches_finite_differences(plrcm: Robot) -> None:
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(5):
        q = rng.uniform(plrcm.lower * 0.5, plrcm.upper * 0.5)
        T, J = plrcm.fk_jacobian(q, "gaze")
        g = angle_gradient(T[:3, :3], UP)
        assert g is not None
        analytic = g @ J[3:]
        numeric = np.array(
            [
                math.remainder(projected_angle(plrcm.fk(q + h * e, "gaze")[:3, :3], UP) - projected_angle(T[:3, :3], UP), 2 * math.pi)
                / h
                for e in np.eye(plrcm.n)
            ]
        )
        np.testing.assert_allclose(analytic, numeric, atol=1e-5)


def test_gradient_undefined_when_looking_along_up() -> None:
    assert angle_gradient(np.eye(3), UP) is None  # view axis z along up: no horizon


@pytest.mark.parametrize("robot_name", ["plrcm", "distal"])
@pytest.mark.parametrize("task", VIEW_TASKS)
def test_upright_variants_keep_the_horizon(task: str, robot_name: str, request: pytest.FixtureRequest) -> None:
    robot = request.getfixturevalue(robot_name)
    plain, plain_moved = horizon_errors(robot, TASKS / f"{task}.yaml")
    errors, moved = horizon_errors(robot, TASKS / f"{task}-upright.yaml")
    assert moved == plain_moved  # the term costs no step (pivot-gaze on plrcm stops at the same step)
    assert moved > 0
    assert errors.max() <= UPRIGHT_BOUND
    if task == "translate-gaze":  # without the term the horizon drifts; with it, it does not
        assert plain.max() > DRIFT
        assert errors.max() < plain.max() / 20


def test_hard_bound_holds_after_every_step(distal: Robot) -> None:
    """translate-gaze-upright also bounds the angle to 1 deg; with the objective switched off
    (weight 0) the bound alone holds it. Like every bound of Table I it bounds the linearized
    angle: the actual angle after a step exceeds it by at most that step's linearization error
    (measured 3.2e-5 rad here), which the controller reports in ``result.nonlinear``."""
    task = load_task(TASKS / "translate-gaze-upright.yaml")
    controller = Controller(distal, task)
    controller.set_weights("upright", 0.0)
    q = distal.home.copy()
    worst = 0.0
    for _ in range(100):
        result = controller.step(q, [1, 0, 0, 0, 0, 0])
        assert result.ok, result.message
        q = q + result.dq
        actual = abs(projected_angle(distal.fk(q, "gaze")[:3, :3], UP))
        worst = max(worst, actual)
        over = max(0.0, actual - math.radians(1.0))
        assert result.nonlinear["upright gaze"] == pytest.approx(over, abs=1e-9)
    assert worst <= math.radians(1.0) + 1e-4
    assert worst > math.radians(0.9)  # the bound, not the objective, is what held it


def test_upright_rows_are_one_dof_objectives(plrcm: Robot) -> None:
    compiled = compile_task(plrcm, load_task(TASKS / "rotate-view-upright.yaml"))
    term = compiled.objective("upright")
    assert term.weights.shape == (1,)
    assert "gaze" in compiled.frames


def test_spec_errors_say_where_and_how() -> None:
    spec = TaskSpec(command="gaze").add_objective("joints", "L").add_upright("joints")
    with pytest.raises(SpecError, match="a upright term needs a Cartesian frame, not joints"):
        compile_task(_plrcm(), spec)
    spec = TaskSpec(command="gaze").add_objective("joints", "L").add_upright("gaze", angle="5 mm")
    with pytest.raises(SpecError, match="unit 'mm' is not allowed for an angle"):
        compile_task(_plrcm(), spec)
    spec = TaskSpec(command="gaze").add_objective("joints", "L").add_upright("gaze", weights=["H", "L"])  # type: ignore[arg-type]
    with pytest.raises(SpecError, match="the upright angle is one DOF: give one weight, got 2"):
        compile_task(_plrcm(), spec)


def _plrcm() -> Robot:
    from ccmc import load_robot

    return load_robot(Path(__file__).resolve().parents[1] / "robots" / "plrcm.yaml")
