"""Staged tasks (Section IV-A-3): switches where they should be, no rebuild between stages."""

from __future__ import annotations

import numpy as np
import pytest
from shipped import ROOT

from ccmc import InputError, Robot, SpecError
from ccmc.spec.loader import parse_source, validate
from ccmc.spec.task import TaskSpec
from ccmc.stages import StagedController
from ccmc.task_file import Task
from ccmc.terms import NormConstraint

TARGET = np.array([15.0, -100.0, -150.0])  # tasks/aim-laser-staged.yaml


def task_from(text: str) -> Task:
    source = parse_source(text, "staged.yaml")
    return Task(validate(TaskSpec, source), source)


BASE = """
command: gaze
objectives:
  - {frame: gaze, weights: [H, H, H, L, L, H]}
  - {frame: joints, weights: L}
constraints:
  - {kind: interval, name: rot, frame: gaze, dofs: [rx, ry, rz], bound: 0.001}
  - {kind: joint-limits}
"""


def test_coarse_then_fine_switches_at_the_threshold(plrcm: Robot) -> None:
    sc = StagedController(plrcm, ROOT / "tasks" / "aim-laser-staged.yaml")
    problem = sc.controller.compiled.problem
    beam = sc.controller.compiled.constraint("beam")
    assert isinstance(beam, NormConstraint)
    run = sc.run()
    assert run.finished and all(s.result.ok for s in run.steps)
    # distance of the gaze centre from the target at the start of each step, from FK
    starts = [run.q0, *run.q[:-1]]
    dist = np.array([np.linalg.norm(plrcm.fk(q, "gaze")[:3, 3] - TARGET) for q in starts])
    stages = [s.stage for s in run.steps]
    first_close = int(np.flatnonzero(dist < 5.0)[0])
    assert stages == ["approach"] * first_close + ["align"] * (len(stages) - first_close)
    assert run.switches() == [(first_close, "align")]
    assert np.linalg.norm(plrcm.fk(run.q[-1], "gaze")[:3, 3] - TARGET) < 0.01  # finished: within 0.01 mm
    assert dist[-1] >= 0.01  # ... and not a step earlier
    # each stage's profile and bounds were in force
    speeds = np.array([np.linalg.norm(s.command[:3]) for s in run.steps])
    np.testing.assert_allclose(speeds[:first_close], 2.0)
    assert speeds[first_close:].max() <= 0.25 + 1e-12
    # one compiled problem throughout: switching set values only
    assert len(sc.controllers) == 1 and sc.controller.compile_count == 1
    assert sc.controller.compiled.problem is problem
    assert beam.bound.constant[0] == pytest.approx(0.05)  # type: ignore[attr-defined]  # align's (approach: 1 mm)
    assert float(sc.controller.problem.cones[0].eps) == pytest.approx(0.05)  # ... and in the last step's data
    weights = sc.controller.compiled.objective("gaze").weights
    assert weights[5] == pytest.approx(1.0)  # align weighs roll H (approach: L)


def test_bounds_and_weights_change_on_entry(plrcm: Robot) -> None:
    sc = StagedController(plrcm, ROOT / "tasks" / "aim-laser-staged.yaml")
    beam = sc.controller.compiled.constraint("beam")
    sc.step(plrcm.home)
    assert isinstance(beam, NormConstraint) and beam.bound.constant[0] == pytest.approx(1.0)  # type: ignore[union-attr]
    assert float(sc.controller.problem.cones[0].eps) == pytest.approx(1.0)
    assert sc.controller.compiled.objective("gaze").weights[5] == pytest.approx(0.1)


def test_switch_on_step_count(plrcm: Robot) -> None:
    task = task_from(
        BASE
        + """
stages:
  - {name: a, steps: 3, command: [1, 0, 0, 0, 0, 0], bounds: {rot: 0.01}}
  - {name: b, steps: 2, command: [0, 1, 0, 0, 0, 0], weights: {gaze: L}}
  - {name: c, steps: 1, command: [0, 0, 1, 0, 0, 0]}
"""
    )
    sc = StagedController(plrcm, task)
    run = sc.run()
    assert run.finished
    assert [s.stage for s in run.steps] == ["a", "a", "a", "b", "b", "c"]
    assert [s.stage_step for s in run.steps] == [1, 2, 3, 1, 2, 1]
    assert [tuple(s.command[:3]) for s in run.steps] == [(1, 0, 0)] * 3 + [(0, 1, 0)] * 2 + [(0, 0, 1)]
    rot = sc.controller.compiled.constraint("rot")
    assert rot.upper is not None and rot.upper.constant[0] == pytest.approx(0.001)  # type: ignore[attr-defined]
    finished = sc.step(run.q[-1])
    assert finished.finished and not finished.result.dq.any()


def test_switch_on_residual(plrcm: Robot) -> None:
    """A stage ends when an objective's residual falls below a value: here the gaze residual of
    a zero command (0) on the first step, so stage b starts at step 2."""
    task = task_from(
        BASE
        + """
stages:
  - {name: still, until: {residual: gaze, below: 1e-9}, command: [0, 0, 0, 0, 0, 0]}
  - {name: move, steps: 2, command: [1, 0, 0, 0, 0, 0]}
"""
    )
    run = StagedController(plrcm, task).run()
    assert [s.stage for s in run.steps] == ["still", "move", "move"]


def test_stage_with_its_own_constraints_has_its_own_problem(plrcm: Robot) -> None:
    task = task_from(
        BASE
        + """
stages:
  - {name: free, steps: 2, command: [1, 0, 0, 0, 0, 0]}
  - name: boxed
    steps: 2
    command: [1, 0, 0, 0, 0, 0]
    constraints:
      - {kind: interval, name: slow, frame: gaze, target: zero, dofs: [x], upper: 0.5 mm}
"""
    )
    sc = StagedController(plrcm, task)
    assert len(sc.controllers) == 2  # both compiled up front
    problems = [c.compiled.problem for c in sc.controllers]
    run = sc.run()
    assert [c.compiled.problem for c in sc.controllers] == problems
    x = [s.result.achieved[0] for s in run.steps]
    assert x[0] > 0.99 and x[1] > 0.99  # free: about the 1 mm commanded
    assert x[2] == pytest.approx(0.5, abs=1e-6) and x[3] == pytest.approx(0.5, abs=1e-6)  # boxed: at 0.5 mm


@pytest.mark.parametrize(
    "stages, message",
    [
        ("  - {name: a, weights: {gase: L}, steps: 1}", "staged.yaml:10:25: stages[0].weights.gase: objective 'gase' does not exist (did you mean 'gaze'?)"),
        ("  - {name: a, bounds: {rott: 1}, steps: 1}", "stages[0].bounds.rott: constraint 'rott' does not exist (did you mean 'rot'?)"),
        ("  - {name: a, bounds: {joint-limits: 1}, steps: 1}", "has no bound a stage can set"),
        ("  - {name: a}\n  - {name: b, steps: 1}", "stage 'a' never ends: give steps and/or until"),
        ("  - {name: a, steps: 1}\n  - {name: a, steps: 1}", "stage name 'a' is used twice"),
        ("  - {name: a, bounds: {rot: 2 mm}, steps: 1}", "unit 'mm' is not allowed for an angle"),
    ],
)
def test_stage_errors_say_where(plrcm: Robot, stages: str, message: str) -> None:
    with pytest.raises(SpecError) as err:
        StagedController(plrcm, task_from(BASE + "stages:\n" + stages + "\n"))
    assert message in str(err.value)


def test_spec_level_errors() -> None:
    with pytest.raises(SpecError, match="until: distance needs a goal in this stage"):
        task_from(BASE + "stages:\n  - {name: a, until: {distance: 1 mm}}\n")
    with pytest.raises(SpecError, match=r"give command .* or goal .*, not both"):
        task_from(BASE + "stages:\n  - {name: a, command: [0,0,0,0,0,0], goal: {position: [0,0,0], speed: 1}}\n")


def test_no_stages_and_no_command(plrcm: Robot) -> None:
    with pytest.raises(SpecError, match="the task has no stages"):
        StagedController(plrcm, task_from(BASE))
    sc = StagedController(plrcm, task_from(BASE + "stages:\n  - {name: a, steps: 1}\n"))
    with pytest.raises(InputError, match="has no command profile"):
        sc.step(plrcm.home)
    assert sc.step(plrcm.home, np.zeros(6)).result.ok  # a command from outside (a joystick) works
