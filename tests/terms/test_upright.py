"""The upright camera of Section VI (ccmc/terms/upright.py): the projected horizon angle.

``phi(q) = atan2(-(u . x_f), u . y_f)``, with u the world up and x_f, y_f the frame's axes
(docs/section6.md): 0 when the image's y-axis points up. Per step it is linearized,
``phi + dphi - angle`` with ``dphi = (d phi / dq) dq``: a one-row objective ``w (...)`` or the
two interval rows ``|...| <= bound``. Here phi comes from ``robot.fk`` alone and its
derivative from finite differences (the ``angle: command`` target from its meaning: phi's
change when the frame moves rigidly with the command); then the term over the Section V runs,
the hard bound, and the spec's errors.
"""

from __future__ import annotations

import math

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, VIEW_TASKS, protocol, robot, task
from steps import actual_violations, compile_text, random_dq, states, term_rows

from ccmc import Controller, Robot, SpecError, TaskSpec, compile_task
from ccmc.kinematics.transforms import elementary
from ccmc.terms.upright import angle_gradient, projected_angle

UP = np.array([0.0, 0.0, 1.0])

UPRIGHT_BOUND = 0.01
"""rad (0.57 deg): largest projected-angle error over the Section V runs with the term on.
Measured: <= 0.0015 rad on translate-gaze, 0.0058 rad on rotate-view (plrcm-distal)."""
DRIFT = 0.05
"""rad: translate-gaze without the term drifts past this (measured 0.064 rad on plrcm, 0.21 on plrcm-distal)."""

TASK = """
command: gaze
objectives:
  - {frame: joints, weights: L}
  - {kind: upright, name: level, frame: gaze, up: [0.1, -0.2, 1], angle: 5 deg, weights: M}
  - {kind: upright, name: turn, frame: camera, angle: command, weights: 2.0}
constraints:
  - {kind: upright, name: horizon, frame: gaze, bound: 1 deg}
  - {kind: upright, name: roll, frame: tool, up: [0, 1, 0], angle: -0.2, bound: 0.05}
  - {kind: upright, name: follow, frame: camera, angle: command, bound: 0.01}
"""
TERMS = {  # name: (frame, up, angle (None: command), weight (objective) or bound (constraint))
    "level": ("gaze", [0.1, -0.2, 1.0], math.radians(5), ("weight", 0.5)),
    "turn": ("camera", [0, 0, 1.0], None, ("weight", 2.0)),
    "horizon": ("gaze", [0, 0, 1.0], 0.0, ("bound", math.radians(1))),
    "roll": ("tool", [0, 1.0, 0], -0.2, ("bound", 0.05)),
    "follow": ("camera", [0, 0, 1.0], None, ("bound", 0.01)),
}


def phi(R: np.ndarray, up: list[float]) -> float:
    """The projected angle (rad) of ``up`` (normalized) from the y-axis of a frame with axes R."""
    u = np.asarray(up) / np.linalg.norm(up)
    return math.atan2(-float(u @ R[:, 0]), float(u @ R[:, 1]))


def linearized(r: Robot, q: np.ndarray, cmd: np.ndarray, name: str) -> tuple[np.ndarray, float]:
    """(d phi / dq, the row's target) by finite differences of FK: the target is
    ``angle - phi(q)``, or for ``angle: command`` the change of phi when the frame moves
    rigidly with the command frame by the command."""
    frame, up, angle, _ = TERMS[name]
    phi0 = phi(r.fk(q, frame)[:3, :3], up)
    g = fd.derivative(lambda x: np.array([fd.wrap(phi(r.fk(x, frame)[:3, :3], up) - phi0)]), q)[0]
    if angle is not None:
        return g, fd.wrap(angle - phi0)
    moved = fd.derivative(
        lambda s: np.array([fd.wrap(phi(fd.moved_with(r, q, "gaze", frame, s[0] * cmd)[:3, :3], up) - phi0)]),
        np.zeros(1),
    )
    return g, float(moved[0, 0])


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_the_finite_differences_of_the_projected_angle(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    for k, (q, cmd) in enumerate(states(r, seed=71 + len(robot_name))):
        for name, (_, _, _, (kind, value)) in TERMS.items():
            g, t = linearized(r, q, cmd, name)
            got = term_rows(ctrl, name, q, cmd)
            where = f"{robot_name} state {k}: {name}"
            if kind == "weight":  # ||w (g dq - t)||: M = w g, r = -w t
                fd.assert_rows(got.B, value * g[None, :], f"{where} M")
                fd.assert_rows(got.V[:, None], np.array([[-value * t]]), f"{where} r")
            else:  # g dq - t <= bound and -(g dq - t) <= bound
                fd.assert_rows(got.B, np.vstack((g, -g)), f"{where} rows")
                fd.assert_rows(got.V[:, None], np.array([[t + value], [-t + value]]), f"{where} right-hand side")


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_actual_violation_is_the_angle_error_after_the_motion_by_fk(robot_name: str, compiled_loops: bool) -> None:
    """``max(0, |phi(q + dq) - phi(q) - t| - bound)`` (wrapped), phi from FK after q + dq."""
    r = robot(robot_name)
    ctrl = compile_text(r, TASK, compiled_loops=compiled_loops)
    rng = np.random.default_rng(77 + len(robot_name))
    bounds = [name for name, term in TERMS.items() if term[3][0] == "bound"]
    largest = dict.fromkeys(bounds, 0.0)
    for q, cmd in states(r, seed=79 + len(robot_name)):
        for scale in (0.0, 1.0, 3.0, 10.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for name in bounds:
                frame, up, _, (_, bound) = TERMS[name]
                _, t = linearized(r, q, cmd, name)
                before, after = phi(r.fk(q, frame)[:3, :3], up), phi(r.fk(q + dq, frame)[:3, :3], up)
                excess = max(0.0, abs(fd.wrap(after - before - t)) - bound)
                assert found[name] == pytest.approx(excess, rel=fd.RTOL, abs=fd.RTOL), (name, q, dq)
                largest[name] = max(largest[name], excess)
    assert all(v > 1e-3 for v in largest.values()), largest


def test_rows_are_zero_when_the_view_axis_is_along_up(plrcm: Robot) -> None:
    """With up along the frame's view axis there is no horizon (rho ~ 0): the objective's row
    and target are 0, and the bound's rows hold whatever dq is (0 <= bound)."""
    up = plrcm.fk(plrcm.home, "gaze")[:3, 2].tolist()
    text = (
        "command: gaze\nobjectives:\n  - {frame: joints, weights: L}\n"
        f"  - {{kind: upright, name: level, frame: gaze, up: {up}, weights: H}}\n"
        f"constraints:\n  - {{kind: upright, name: horizon, frame: gaze, up: {up}, bound: 0.01}}\n"
    )
    ctrl = compile_text(plrcm, text)
    cmd = np.array([1.0, 0, 0, 0, 0, 0.01])
    level, horizon = term_rows(ctrl, "level", plrcm.home, cmd), term_rows(ctrl, "horizon", plrcm.home, cmd)
    assert not np.any(level.B) and not np.any(level.V)
    assert not np.any(horizon.B) and np.array_equal(horizon.V, [0.01, 0.01])


def horizon_errors(r: Robot, task_name: str) -> tuple[np.ndarray, int]:
    """Per step of the task's protocol from home: the projected angle minus its reference.

    The reference is 0 (upright), except on rotate-view, whose command turns the horizon on
    purpose: there it is the start angle minus the commanded roll so far. Stops at the first
    step that does not move (q would not change again). Returns (errors, moving steps).
    """
    t = task(task_name)
    command, steps = protocol(t)
    controller = Controller(r, t)
    q = r.home.copy()
    phi0 = projected_angle(r.fk(q, "gaze")[:3, :3], UP)
    errors = []
    moved = 0
    for k in range(1, steps + 1):
        result = controller.step(q, command)
        if not result.moved:
            break
        moved += 1
        q = q + result.dq
        angle = projected_angle(r.fk(q, "gaze")[:3, :3], UP)
        reference = phi0 - k * command[5] if t.spec.command == "gaze" else 0.0
        errors.append(math.remainder(angle - reference, 2 * math.pi))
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
                math.remainder(
                    projected_angle(plrcm.fk(q + h * e, "gaze")[:3, :3], UP) - projected_angle(T[:3, :3], UP),
                    2 * math.pi,
                )
                / h
                for e in np.eye(plrcm.n)
            ]
        )
        np.testing.assert_allclose(analytic, numeric, atol=1e-5)


def test_gradient_undefined_when_looking_along_up() -> None:
    assert angle_gradient(np.eye(3), UP) is None  # view axis z along up: no horizon


@pytest.mark.parametrize("robot_name", ["plrcm", "plrcm-distal"])
@pytest.mark.parametrize("view", VIEW_TASKS)
def test_upright_variants_keep_the_horizon(view: str, robot_name: str) -> None:
    plain, plain_moved = horizon_errors(robot(robot_name), view)
    errors, moved = horizon_errors(robot(robot_name), f"{view}-upright")
    assert moved == plain_moved  # the term costs no step (pivot-gaze on plrcm stops at the same step)
    assert moved > 0
    assert errors.max() <= UPRIGHT_BOUND
    if view == "translate-gaze":  # without the term the horizon drifts; with it, it does not
        assert plain.max() > DRIFT
        assert errors.max() < plain.max() / 20


def test_hard_bound_holds_after_every_step(distal: Robot) -> None:
    """translate-gaze-upright also bounds the angle to 1 deg; with the objective switched off
    (weight 0) the bound alone holds it. Like every bound of Table I it bounds the linearized
    angle: the actual angle after a step exceeds it by at most that step's linearization error
    (measured 3.2e-5 rad here), which the controller reports in ``result.nonlinear``."""
    controller = Controller(distal, task("translate-gaze-upright"))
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
    compiled = compile_task(plrcm, task("rotate-view-upright"))
    term = compiled.objective("upright")
    assert term.weights.shape == (1,)
    assert "gaze" in compiled.frames


def test_spec_errors_say_where_and_how(plrcm: Robot) -> None:
    spec = TaskSpec(command="gaze").add_objective("joints", "L").add_upright("joints")
    with pytest.raises(SpecError, match="a upright term needs a Cartesian frame, not joints"):
        compile_task(plrcm, spec)
    spec = TaskSpec(command="gaze").add_objective("joints", "L").add_upright("gaze", angle="5 mm")
    with pytest.raises(SpecError, match="unit 'mm' is not allowed for an angle"):
        compile_task(plrcm, spec)
    spec = TaskSpec(command="gaze").add_objective("joints", "L").add_upright("gaze", weights=["H", "L"])  # type: ignore[arg-type]
    with pytest.raises(SpecError, match="the upright angle is one DOF: give one weight, got 2"):
        compile_task(plrcm, spec)
