"""The paper's Section V-C / VI claims, checked on ccmc's runs (100 steps from q = 0 each).

Table I's bounds are written out here, independently of the task files and the compiler,
and the gaze-frame target of zoom-gaze is carried over from the camera command by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from shipped import VIEW_TASKS, task

from ccmc import Controller, Robot
from ccmc.simulate import Trajectory, simulate

TOL = 1e-6  # the controller verifies hard constraints to this tolerance (mm / rad)
SCALE = np.array([np.pi / 180] * 3 + [1.0] * 3)  # eq. (21): 1 mm weighs like 1 degree


@pytest.fixture(scope="module")
def runs(plrcm: Robot, distal: Robot) -> dict[tuple[str, str], Trajectory]:
    out = {}
    for name, robot in (("plrcm", plrcm), ("plrcm-distal", distal)):
        for t in VIEW_TASKS:
            out[t, name] = simulate(robot, task(t))
    return out


@pytest.fixture(scope="module")
def closed(plrcm: Robot) -> dict[str, Trajectory]:
    return {t: simulate(plrcm, task(t), mode="closed-loop") for t in VIEW_TASKS}


@pytest.fixture(scope="module")
def tuned(distal: Robot) -> Trajectory:
    t = task("rotate-view")
    c = Controller(distal, t)
    c.set_weights("joints", 0.001)  # Table I's L (0.1), 100x lower
    return simulate(distal, t, controller=c)


def carried(T_base_c: np.ndarray, T_base_g: np.ndarray, dx_c: np.ndarray) -> np.ndarray:
    """The gaze-frame displacement of a rigid camera displacement dx_c = [v, w] (camera axes)."""
    T_c_g = np.linalg.inv(T_base_c) @ T_base_g
    R, p = T_c_g[:3, :3], T_c_g[:3, 3]
    v, w = dx_c[:3], dx_c[3:]
    return np.concatenate([R.T @ (v + np.cross(w, p)), R.T @ w])


def table_i_excess(task: str, robot: Robot, run: Trajectory, k: int) -> float:
    """How far step k's linearized gaze displacement is outside Table I's bounds (<= 0: inside)."""
    q, dq, cmd = run.q_before(k), run.results[k].dq, run.commands[k]
    dx_g = robot.jacobian(q, "gaze") @ dq
    if task == "zoom-gaze":
        target = carried(robot.fk(q, "camera"), robot.fk(q, "gaze"), cmd)
        e = np.abs(dx_g - target)
        bounds = np.array([0.001 * np.linalg.norm(cmd[:3])] * 3 + [0.001] * 3)
    elif task == "translate-gaze":
        e = np.abs(dx_g - cmd)[[0, 1, 3, 4, 5]]
        bounds = np.array([0.001 * np.linalg.norm(cmd[:3])] * 2 + [0.001] * 3)
    else:  # rotate-view, pivot-gaze
        e = np.abs(dx_g - cmd)
        bounds = np.array([0.01] * 3 + [0.001 * np.linalg.norm(cmd[3:])] * 3)
    return float(np.max(e - bounds))


def test_zoom_target_is_table_i_negation_for_a_pure_zoom(plrcm: Robot) -> None:
    q0 = np.zeros(8)
    dx = carried(plrcm.fk(q0, "camera"), plrcm.fk(q0, "gaze"), np.array([0, 0, 1.0, 0, 0, 0]))
    assert np.allclose(dx, [0, 0, -1, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("task", ["translate-gaze", "zoom-gaze", "rotate-view"])
def test_redundant_robot_is_ok_at_every_step_within_table_i(task: str, runs, plrcm: Robot) -> None:
    run = runs[task, "plrcm"]
    assert run.statuses == ["ok"] * 100
    worst = max(table_i_excess(task, plrcm, run, k) for k in range(100))
    assert worst <= TOL
    if task != "zoom-gaze":  # for gaze-commanded tasks, res.achieved is that displacement
        k = 50
        assert np.allclose(run.results[k].achieved, plrcm.jacobian(run.q_before(k), "gaze") @ run.results[k].dq)


def test_pivot_gaze_on_plrcm_stops_at_base_axis_limits_and_never_moves_again(runs, plrcm: Robot) -> None:
    run = runs["pivot-gaze", "plrcm"]
    first = run.statuses.index("infeasible")
    assert 50 < first < 100  # the paper: the 80th step; ccmc's joint limits are its own choice
    assert run.statuses[:first] == ["ok"] * first
    assert max(table_i_excess("pivot-gaze", plrcm, run, k) for k in range(first)) <= TOL
    q = run.q_before(first)
    at_limit = [
        name
        for name, v, lo, hi in zip(plrcm.joint_names, q, plrcm.lower, plrcm.upper, strict=True)
        if min(abs(v - lo), abs(v - hi)) <= 1e-6
    ]
    assert at_limit and set(at_limit) <= {"d1", "d2", "d3"}
    assert run.statuses[first:] == ["infeasible"] * (100 - first)
    assert np.all(run.dq[first:] == 0)
    assert np.all(run.q[first:] == q)


def test_ccmc_never_leaves_the_joint_limits(runs, closed, tuned) -> None:
    for run in [*runs.values(), *closed.values(), tuned]:
        lo, hi = run.robot.lower, run.robot.upper
        assert np.all(run.q >= lo - 1e-9) and np.all(run.q <= hi + 1e-9), run.task.name


def test_closed_loop_target_on_the_redundant_robot(closed, runs) -> None:
    for name, run in closed.items():
        stop = run.stop()
        n = 100 if stop is None else stop.step - 1
        err = run.tracking_error("gaze")
        assert err.position[:n].max() <= 0.1, name
        assert err.rotation[:n].max() <= 0.002, name
        assert (stop is None) == (name != "pivot-gaze")
    # without the loop closed, translate-gaze drifts by millimetres (about 5 mm and 0.1 rad)
    drift = runs["translate-gaze", "plrcm"].tracking_error("gaze")
    assert drift.position.max() > 1.0 and drift.rotation.max() > 0.02


def rotate_view_per_step(run: Trajectory) -> tuple[float, float]:
    achieved = np.array([r.achieved for r in run.results])
    shortfall = 1 - achieved[:, 5].mean() / 0.01
    shift = float(np.linalg.norm(achieved[:, :3], axis=1).mean())
    return float(shortfall), shift


def test_deficient_rotate_view_is_not_quite_exact_with_table_i_weights(runs) -> None:
    """The paper: exact. Table I's weights: ~0.7% short in rotation, ~0.2 mm/step gaze-centre shift."""
    run = runs["rotate-view", "plrcm-distal"]
    assert run.statuses == ["ok"] * 100
    shortfall, shift = rotate_view_per_step(run)
    assert 0.005 < shortfall < 0.009
    assert 0.15 < shift < 0.25


def test_tuning_joint_weights_down_gives_theta8_alone(tuned, distal: Robot) -> None:
    assert tuned.statuses == ["ok"] * 100
    gaze = tuned.poses("gaze")
    start = distal.fk(tuned.q0, "gaze")
    centre_shift = np.linalg.norm(gaze[:, :3, 3] - start[:3, 3], axis=1)
    assert centre_shift.max() < 0.01  # mm, over the whole run
    motion = np.abs(tuned.q - tuned.q0).max(axis=0)
    theta8 = distal.joint_names.index("theta8")
    assert motion[theta8] == pytest.approx(1.0, abs=1e-3)  # the camera rotation does the rotating
    others = np.arange(8) != theta8
    rotary = others & ~distal.prismatic
    assert motion[rotary].max() < 1e-3  # rad, over the run: 1000x less than theta8
    assert motion[others & distal.prismatic].max() <= 100 * 0.0001 + 1e-9  # mm: within the locks' band
    shortfall, _ = rotate_view_per_step(tuned)
    assert abs(shortfall) < 1e-4


@pytest.mark.parametrize(
    ("task", "weights"),
    [("translate-gaze", "HHHLLH"), ("zoom-gaze", "LLHLLH"), ("pivot-gaze", "LLLHHH")],
)
def test_deficient_robot_approximates_with_the_largest_errors_in_low_weight_dof(task: str, weights: str, runs) -> None:
    run = runs[task, "plrcm-distal"]
    assert run.statuses == ["ok"] * 100
    # per-step error of the command frame's displacement, in eq. (21)'s common units
    err = np.abs(np.array([r.achieved for r in run.results]) - run.commands) * SCALE
    low = np.array([w == "L" for w in weights])
    assert err[:, low].max() > 10 * err[:, ~low].max()
    assert run.tracking_error("gaze").position[-1] > 1.0  # approximated, not tracked
