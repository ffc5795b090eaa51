"""Passive joints and a time-varying fulcrum (the paper's HISAR): robots/passive-wrist.yaml.

The passive gimbal's dq are unknowns of the QP, tied to the active joints by the rcm
(fulcrum) constraint; only active joints are commanded. The tests also run the "real" robot:
the active joints move by the commanded dq and the passive ones settle where the port puts
the shaft (``settle_passive``), and compare that with the controller's prediction.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import shipped
from shipped import ROOT, VIEW_TASKS

from ccmc import Controller, Robot, SpecError, compile_task, load_robot
from ccmc.passive import commanded, settle_passive
from ccmc.terms.rcm import port_distance

EPS = 0.5  # mm, tasks/rcm-*.yaml
PREDICTION = 0.005
"""rad: largest gap between predicted and settled passive joints in a step (measured 0.0032:
the shaft may sit up to eps off the port in the prediction, ~0.5 mm / 150 mm)."""


def test_passive_joints_are_not_free(wrist: Robot) -> None:
    assert [wrist.joint_names[i] for i in np.flatnonzero(wrist.passive)] == ["theta6", "theta7"]
    assert wrist.n_free == 5 and not wrist.redundant


def test_task_without_fulcrum_is_refused(wrist: Robot) -> None:
    with pytest.raises(SpecError, match="has passive joints \\(theta6, theta7\\) that only a fulcrum determines"):
        compile_task(wrist, shipped.task("translate-gaze"))


def test_fulcrum_on_a_frame_before_the_wrist_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "r.yaml"
    shutil.copy(ROOT / "robots" / "passive-wrist.yaml", tmp_path)  # extend names a file in the same folder
    path.write_text("extend: passive-wrist.yaml\nframes:\n  head: {after: theta5}\n")
    robot = load_robot(path)
    task = shipped.task("rcm-translate-gaze")
    task.spec.constraints[0].frame = "head"  # type: ignore[union-attr]
    with pytest.raises(SpecError, match="passive joints theta6, theta7 do not move the frame of any rcm constraint"):
        compile_task(robot, task)


def test_settle_puts_the_shaft_through_the_port(wrist: Robot) -> None:
    q = wrist.home.copy()
    q[:3] = [12.0, -7.0, 5.0]  # the stage moves; the gimbal has not followed yet
    assert port_distance(wrist.fk(q, "tool"), np.zeros(3)) > 5
    settled = settle_passive(wrist, q, "tool", np.zeros(3))
    assert port_distance(wrist.fk(settled, "tool"), np.zeros(3)) < 1e-8
    np.testing.assert_array_equal(settled[~wrist.passive], q[~wrist.passive])


@pytest.mark.parametrize("task", VIEW_TASKS)
def test_view_tasks_through_the_port(wrist: Robot, task: str) -> None:
    t = shipped.task(f"rcm-{task}")
    assert t.spec.protocol is not None
    controller = Controller(wrist, t)
    q = wrist.home.copy()
    gaps = []
    for _ in range(t.spec.protocol.steps):
        result = controller.step(q, t.spec.protocol.command)
        assert result.ok, result.message
        predicted = q + result.dq  # passive entries: the predicted passive motion
        assert port_distance(wrist.fk(predicted, "tool"), np.zeros(3)) <= EPS
        # the real robot: servos execute the active part, the port moves the gimbal
        real = settle_passive(wrist, q + commanded(wrist, result.dq), "tool", np.zeros(3))
        gaps.append(np.abs(real - predicted).max())
        q = real
    assert max(gaps) <= PREDICTION
    assert np.abs(q[wrist.passive]).max() > 0.05  # the wrist did move


def test_commanded_zeroes_the_passive_joints(wrist: Robot) -> None:
    dq = np.arange(1.0, 8.0)
    np.testing.assert_array_equal(commanded(wrist, dq), [1, 2, 3, 4, 5, 0, 0])


def test_moving_fulcrum_is_followed(wrist: Robot) -> None:
    """The port moves 10 mm in 50 steps (a shifting body wall), the operator holds still: with
    the port updated every step (no rebuild) the predicted shaft passes within eps of it and the
    prediction matches the settled wrist; with a stale port it does not."""
    task = shipped.task("rcm-rotate-view")
    for follow in (True, False):
        controller = Controller(wrist, task)
        term = controller.compiled.constraint("port")
        q = wrist.home.copy()
        worst = gap = 0.0
        for k in range(1, 51):
            port = np.array([0.2 * k, -0.1 * k, 0.05 * k])
            if follow:
                term.set_port(port)  # type: ignore[attr-defined]
            result = controller.step(q, np.zeros(6))
            assert result.moved, result.message
            assert result.ok or not follow, result.message
            predicted = q + result.dq
            worst = max(worst, port_distance(wrist.fk(predicted, "tool"), port))
            q = settle_passive(wrist, q + commanded(wrist, result.dq), "tool", port)
            gap = max(gap, np.abs(q - predicted).max())
        assert controller.compile_count == 1
        if follow:
            assert worst <= EPS and gap <= PREDICTION
        else:  # the prediction is wrong: the shaft is predicted far from where the port is
            assert worst > 5 * EPS and gap > 5 * PREDICTION
