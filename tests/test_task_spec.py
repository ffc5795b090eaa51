"""Task files: every kind of error names file:line:col, the field, and how to fix it."""

from __future__ import annotations

from pathlib import Path

import pytest

import ccmc
from ccmc.compiler import compile_task

ROOT = Path(__file__).resolve().parents[1]

GOOD = """\
name: t
command: gaze
objectives:
  - frame: gaze
    weights: [H, H, H, L, L, H]
  - frame: joints
    weights: L
constraints:
  - kind: interval
    frame: gaze
    dofs: [x, y]
    bound: {relative: 0.001}
  - kind: joint-limits
"""


@pytest.fixture(scope="module")
def plrcm() -> ccmc.Robot:
    return ccmc.load_robot(ROOT / "robots" / "plrcm.yaml")


def errors(tmp_path: Path, text: str, robot: ccmc.Robot | None = None) -> list[str]:
    path = tmp_path / "task.yaml"
    path.write_text(text)
    with pytest.raises(ccmc.SpecError) as info:
        task = ccmc.load_task(path)
        if robot is not None:
            compile_task(robot, task)
    return [str(i).replace(str(path), "task.yaml") for i in info.value.issues]


def test_good_task_compiles(tmp_path: Path, plrcm: ccmc.Robot) -> None:
    path = tmp_path / "task.yaml"
    path.write_text(GOOD)
    compile_task(plrcm, ccmc.load_task(path))


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "    weights: L\n",
            "    weights: L\n    wieghts: 2\n",
            "task.yaml:8:5: objectives[1].wieghts: unknown key 'wieghts' (did you mean 'weights'?); "
            "valid keys: name, when, frame, target, weights, scale",
        ),
        (
            "kind: interval",
            "kind: intervall",
            "task.yaml:9:5: constraints[0].kind: unknown kind 'intervall' (did you mean 'interval'?); "
            "choose from interval, norm, polygon, linear, joint-limits",
        ),
        ("  - frame: joints\n", "  - frme: joints\n", "task.yaml:6:5: objectives[1].frme: unknown key 'frme' (did you mean 'frame'?); valid keys: name, when, frame, target, weights, scale"),
        ("command: gaze\n", "", "task.yaml:1:1: command: required key is missing"),
        ("    bound: {relative: 0.001}\n", "    bound: {relative: -1}\n", "task.yaml:12:13: constraints[0].bound.relative: Input should be greater than or equal to 0"),
        ("    bound: {relative: 0.001}\n", "    bound: 1\n    upper: 2\n", "task.yaml:9:5: constraints[0]: give either bound or lower/upper, not both"),
        ("name: t\n", "name: t\nprotocol: {steps: 10, command: [1, 0]}\n", "task.yaml:2:23: protocol.command: command needs 6 numbers [x, y, z, rx, ry, rz], got 2"),
        ("    weights: L\n", "    weights: {a: 1}\n", "task.yaml:7:5: objectives[1].weights: Input should be a valid list or a valid number"),
        ("name: t\n", "name: t\n  bad: [\n", "task.yaml:2:6: YAML syntax error: mapping values are not allowed"),
        ("name: t\n", "name: !!python/object/apply:os.system ['true']\n", "task.yaml:1:1: name: unsupported YAML tag '!!python/object/apply:os.system'"),
        ("name: t\n", "name: t\nname: u\n", "task.yaml:2:1: name: duplicate key"),
    ],
)
def test_file_errors(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert old in GOOD
    found = errors(tmp_path, GOOD.replace(old, new, 1))
    assert any(e.startswith(expected) for e in found), found
    assert len(found) == 1, found  # one error, not one per member of a union


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("command: gaze", "command: gaez", "task.yaml:2:1: command: frame 'gaez' does not exist on robot 'plrcm' (did you mean 'gaze'?); frames: tool, camera, gaze, joints"),
        ("  - frame: gaze\n", "  - frame: gazee\n", "task.yaml:4:5: objectives[0].frame: frame 'gazee' does not exist on robot 'plrcm' (did you mean 'gaze'?)"),
        ("[H, H, H, L, L, H]", "[H, H]", "task.yaml:5:5: objectives[0].weights: gaze has 6 DOF, got 2 weights"),
        ("[H, H, H, L, L, H]", "HHXLLH", "task.yaml:5:5: objectives[0].weights: weights 'HHXLLH': use letters H, M, L (e.g. 'HHHLLH') or numbers"),
        ("[H, H, H, L, L, H]", "[H, H, H, L, L, -1]", "task.yaml:5:30: objectives[0].weights[5]: a weight is a number from 0 to 1e+06 (ccmc.limits.MAX_WEIGHT)"),
        ("dofs: [x, y]", "dofs: [x, yy]", "task.yaml:11:5: constraints[0].dofs: unknown DOF 'yy' (did you mean 'y'?); choose from x, y, z, rx, ry, rz"),
        ("dofs: [x, y]", "dofs: [x, rx]", "task.yaml:12:5: constraints[0].bound: relative bound over translation and rotation DOF: say of: translation, rotation or all"),
        ("    frame: gaze\n    dofs", "    frame: joints\n    dofs", "task.yaml:11:5: constraints[0].dofs: unknown joint 'x'"),
        ("    weights: L\n", "    weights: L\n    target: command\n", "task.yaml:8:5: objectives[1].target: target 'command' needs a Cartesian frame"),
        ("  - kind: joint-limits\n", "  - kind: joint-limits\n    joints: [d3, d9]\n", "task.yaml:14:5: constraints[1].joints: unknown joint 'd9'; joints: d1, d2, d3, theta4, theta5, d6, theta7, theta8"),
        (
            "kind: interval\n    frame: gaze\n    dofs: [x, y]",
            "kind: polygon\n    frame: gaze\n    dofs: [x, y, z]",
            "task.yaml:11:5: constraints[0].dofs: a polygon (eq. 4) approximates a 2-D norm: give exactly 2 DOF, got 3",
        ),
        ("  - kind: joint-limits\n", "  - kind: linear\n    frame: gaze\n    dofs: [x]\n    H: [[1, 2]]\n    h: [0]\n", "task.yaml:16:5: constraints[1].H: H has 2 columns but 1 DOF are selected"),
        ("    bound: {relative: 0.001}\n", "    bound: 5 parsecs\n", "task.yaml:12:5: constraints[0].bound: unit 'parsecs' is not allowed for a length; use mm"),
    ],
)
def test_errors_against_a_robot(tmp_path: Path, plrcm: ccmc.Robot, old: str, new: str, expected: str) -> None:
    assert old in GOOD
    found = errors(tmp_path, GOOD.replace(old, new, 1), plrcm)
    assert any(e.startswith(expected) for e in found), found


def test_all_errors_reported_at_once(tmp_path: Path, plrcm: ccmc.Robot) -> None:
    text = GOOD.replace("command: gaze", "command: gaez").replace("[H, H, H, L, L, H]", "[H]")
    found = errors(tmp_path, text, plrcm)
    assert len(found) == 2


def test_no_objective_is_an_error(tmp_path: Path, plrcm: ccmc.Robot) -> None:
    found = errors(tmp_path, "command: gaze\nconstraints:\n  - kind: joint-limits\n", plrcm)
    assert found == ["task.yaml:1:1: objectives: a task needs at least one objective, e.g. {frame: joints, weights: L}"]


def test_shipped_tasks_validate_against_every_pl_robot(plrcm: ccmc.Robot) -> None:
    for robot_file in ("plrcm.yaml", "plrcm-distal.yaml", "plrcm-0deg.yaml"):
        robot = ccmc.load_robot(ROOT / "robots" / robot_file)
        for task_file in sorted((ROOT / "tasks").glob("*.yaml")):
            compile_task(robot, ccmc.load_task(task_file))


def test_no_objective_for_this_robot_is_an_error(tmp_path: Path) -> None:
    distal = ccmc.load_robot(ROOT / "robots" / "plrcm-distal.yaml")
    text = "command: gaze\nobjectives:\n  - frame: gaze\n    weights: H\n    when: redundant\n"
    found = errors(tmp_path, text, distal)
    assert found == [
        "task.yaml:2:1: objectives: no objective applies to robot 'plrcm-distal' (deficient: 5 free axes); "
        "give at least one objective `when: always` or `when: deficient`"
    ]
