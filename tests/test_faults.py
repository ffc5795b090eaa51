"""Faults never move the robot: each returns dq = 0 with its status (issue 6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shipped
from shipped import ROOT

import ccmc
from ccmc.backends.base import Backend, SolveOutcome

CMD = np.array([1.0, 0, 0, 0, 0, 0])


@pytest.fixture()
def controller(plrcm: ccmc.Robot) -> ccmc.Controller:
    return ccmc.Controller(plrcm, shipped.task("translate-gaze"))


def held(res: ccmc.StepResult, status: str) -> None:
    assert res.status == status, (res.status, res.message)
    assert res.status in ccmc.STATUSES
    assert not res.moved
    assert not np.any(res.dq)
    assert res.message


@pytest.mark.parametrize(
    ("q", "cmd", "text"),
    [
        (np.zeros(7), CMD, "q must have 8 entries"),
        (np.full(8, np.nan), CMD, "q must be finite"),
        ([0, 0, 0, 0, 0, 0, 0, np.inf], CMD, "not finite: theta8"),
        ("zeros", CMD, "q must be"),
        (np.zeros(8), np.zeros(5), "command must have 6 entries"),
        (np.zeros(8), [np.nan, 0, 0, 0, 0, 0], "command must be finite"),
        (np.zeros(8), None, "command must be 6 numbers"),
    ],
)
def test_invalid_input(controller: ccmc.Controller, q, cmd, text: str) -> None:
    res = controller.step(q, cmd)
    held(res, "invalid-input")
    assert text in res.message


def test_invalid_input_raises_when_asked(plrcm: ccmc.Robot) -> None:
    c = ccmc.Controller(plrcm, shipped.task("translate-gaze"), raise_errors=True)
    with pytest.raises(ccmc.InputError):
        c.step(np.zeros(3), CMD)


class Scripted(Backend):
    """A backend that returns what the test wants (or raises)."""

    name = "scripted"

    def __init__(self, outcome: SolveOutcome | Exception) -> None:
        self.outcome = outcome

    def solve(self, problem: object = None) -> SolveOutcome:
        if isinstance(self.outcome, Exception):
            raise self.outcome
        return self.outcome


@pytest.mark.parametrize(
    ("outcome", "status", "text"),
    [
        (SolveOutcome("error", None, "solver status numerical error"), "solver-error", "numerical error"),
        (RuntimeError("segfault-ish"), "solver-error", "RuntimeError: segfault-ish"),
        (SolveOutcome("optimal", np.full(8, np.nan)), "solver-error", "non-finite"),
        (SolveOutcome("optimal", np.zeros(3)), "solver-error", "wrongly shaped"),
        (SolveOutcome("optimal", None), "solver-error", ""),
        # d1 = 5 mm moves the gaze far beyond Table I's 0.001 mm bound: caught by the check
        (SolveOutcome("optimal", np.array([5.0, 0, 0, 0, 0, 0, 0, 0])), "unverified", "interval gaze"),
    ],
)
def test_solver_faults(controller: ccmc.Controller, outcome, status: str, text: str) -> None:
    controller.backend = Scripted(outcome)
    controller.fallback = None  # no second solver: the step holds
    res = controller.step(np.zeros(8), CMD)
    held(res, status)
    assert text in res.message


def test_solver_dq_beyond_joint_limit_is_clipped_exactly(plrcm: ccmc.Robot) -> None:
    """A solver's tiny overshoot of a joint limit is clipped so that q + dq is inside, exactly."""
    task = ccmc.new_task("gaze")
    task.add_objective("joints", weights="L")
    task.add_constraint("joint-limits")
    c = ccmc.Controller(plrcm, task)
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform(plrcm.lower, plrcm.upper)
        q[0] = plrcm.upper[0] - rng.uniform(0, 1e-3)
        q[3] = plrcm.lower[3] + rng.uniform(0, 1e-3)
        dq = np.zeros(8)
        dq[0] = plrcm.upper[0] - q[0] + 1e-10  # interior-point answers land within ~1e-10 of a bound
        dq[3] = plrcm.lower[3] - q[3] - 1e-10
        c.backend = Scripted(SolveOutcome("optimal", dq))
        c.fallback = None
        res = c.step(q, CMD)
        assert res.moved, res.message
        assert np.all(q + res.dq <= plrcm.upper) and np.all(q + res.dq >= plrcm.lower)
        assert abs(res.dq[0] - dq[0]) < 1e-9


def test_deadline(plrcm: ccmc.Robot) -> None:
    c = ccmc.Controller(plrcm, shipped.task("translate-gaze"), deadline=1e-9)
    res = c.step(np.zeros(8), CMD)
    held(res, "deadline")
    assert "budget" in res.message
    relaxed = ccmc.Controller(plrcm, shipped.task("translate-gaze"), deadline=10.0)
    assert relaxed.step(np.zeros(8), CMD).ok


def test_start_outside_limits_moves_no_joint_further_out(controller: ccmc.Controller, plrcm: ccmc.Robot) -> None:
    q = np.zeros(8)
    q[2] = 101.0  # d3 1 mm above its upper limit
    q[3] = -1.25  # theta4 below its lower limit
    for cmd in (CMD, -CMD, np.array([0, 1.0, 0, 0, 0, 0])):
        res = controller.step(q, cmd)
        assert res.status in ("outside-limits", "infeasible"), res.message
        if res.moved:
            assert "d3" in res.message and "theta4" in res.message
            assert q[2] + res.dq[2] <= q[2] and q[3] + res.dq[3] >= q[3]
            inside = np.ones(8, dtype=bool)
            inside[[2, 3]] = False
            assert np.all((q + res.dq)[inside] <= plrcm.upper[inside])
            assert np.all((q + res.dq)[inside] >= plrcm.lower[inside])
        else:
            assert not np.any(res.dq)
    assert any(controller.step(q, c).moved for c in (CMD, -CMD))


def test_singular_configuration(tmp_path: Path) -> None:
    """A stretched planar 2-link arm cannot move its tip along the links: x is unverifiable."""
    robot_file = tmp_path / "planar.yaml"
    robot_file.write_text(
        "name: planar\nredundant: true\njoints:\n  a: {lower: -3, upper: 3}\n  b: {lower: -3, upper: 3}\n"
        "chain:\n  - rz: a\n  - tx: 100\n  - rz: b\n  - tx: 100\nframes:\n  tip: {after: end}\n"
    )
    robot = ccmc.load_robot(robot_file)
    task = ccmc.new_task("tip")
    task.add_objective("tip", weights=[1, 1, 0, 0, 0, 0])
    task.add_objective("joints", weights="L")
    task.add_constraint("interval", "tip", dofs="x y", bound=0.01)
    task.add_constraint("joint-limits")
    c = ccmc.Controller(robot, task)
    # along y the linear model is exact to first order only: x moves by ~y^2/L, unseen by J
    held(c.step(np.zeros(2), [0, 5, 0, 0, 0, 0]), "singular")
    assert "frame 'tip' is singular" in c.step(np.zeros(2), [0, 5, 0, 0, 0, 0]).message
    small = c.step(np.zeros(2), [0, 0.1, 0, 0, 0, 0])  # its x error (~1e-4 mm) is within the bound
    assert small.ok, small.message
    bent = c.step(np.array([0.3, 0.6]), [0.1, 0, 0, 0, 0, 0])
    assert bent.ok, bent.message


def test_singular_frame_whose_constraints_hold_moves() -> None:
    """The tool tip of the distal PLRCM sits at the mechanism's RCM: its translation rows are
    rank-deficient, yet rotating about the RCM keeps them exact, so aim-laser runs."""
    robot = shipped.robot("plrcm-distal")
    c = ccmc.Controller(robot, shipped.task("aim-laser"))
    q = np.zeros(8)
    for _ in range(5):
        res = c.step(q, [1, 0.5, 0, 0, 0, 0])
        assert res.ok, res.message
        q = q + res.dq


def test_nonlinear_residual_reported(controller: ccmc.Controller) -> None:
    small = controller.step(np.zeros(8), CMD)
    large = controller.step(np.zeros(8), 40 * CMD)
    assert small.ok and large.ok
    assert set(small.nonlinear) == {"interval gaze", "interval gaze #2", "joint-limits"}
    assert small.nonlinear["joint-limits"] == 0.0
    # a 40 mm step is far outside the linear regime: its real motion breaks the 0.001 bounds more
    assert large.nonlinear["interval gaze"] > small.nonlinear["interval gaze"]
    assert large.nonlinear["interval gaze"] > 1e-3


def test_statuses_are_a_closed_documented_set() -> None:
    from typing import get_args

    from ccmc.result import Status

    assert set(get_args(Status)) == set(ccmc.STATUSES)
    readme = (ROOT / "README.md").read_text()
    for status in ccmc.STATUSES:
        assert f"`{status}`" in readme, f"README does not document status {status}"
